"""Files a command writes: atomically, into a checked output folder."""

from __future__ import annotations

import os
from pathlib import Path

from ._config import ConfigError


def atomic_write(path: Path, data: str | bytes) -> None:
    """Write a file so that it is either absent or complete: a temporary file in the
    same folder, flushed and fsync-ed, then renamed over `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    mode = "wb" if isinstance(data, bytes) else "w"
    with open(tmp, mode) as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def check_out_dir(out: str | Path) -> Path:
    """`--out DIR` as a Path, refused (a `ConfigError`) if it exists and is not a folder.
    Nothing is created: a command makes it once its inputs are valid."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} exists and is not a directory")
    return out


def read_csv(path: str | Path, error: type[Exception], expected: str) -> tuple[str, list[str], list[list[str]]]:
    """A CSV log's `(name, header, data rows)`, the header's names stripped; `error`
    (naming the file) if it cannot be read, is empty or names a column twice.
    `expected` lists the columns, for the message of an empty file."""
    import csv
    import io

    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"cannot read log {name!r}: {getattr(e, 'strerror', None) or e}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not any(c.strip() for c in rows[0]):
        raise error(f"{name}: empty file; the first line must be a header naming the columns {expected}")
    header = [c.strip() for c in rows[0]]
    dup = next((c for c in header if c and header.count(c) > 1), None)
    if dup is not None:
        raise error(f"{name}: column {dup!r} appears twice in the header")
    return name, header, rows[1:]
