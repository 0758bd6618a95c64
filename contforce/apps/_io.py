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


def check_row(name: str, line: int, row: list[str], header: list[str], error: type[Exception]) -> None:
    """`error` naming the line if a data row is empty or has another number of cells
    than the header."""
    if not row or all(not c.strip() for c in row):
        raise error(f"{name} line {line}: empty row")
    if len(row) != len(header):
        raise error(f"{name} line {line}: {len(row)} cells, but the header has {len(header)}")


def parse_number(name: str, line: int, column: str, cell: str, error: type[Exception], *,
                 empty: bool = False) -> float:
    """A log cell as a finite float; NaN for an empty cell where `empty` allows it;
    otherwise `error` naming the line, the column and the cell."""
    import math

    cell = cell.strip()
    if not cell and empty:
        return math.nan
    if not cell:
        raise error(f"{name} line {line}, column {column!r}: empty (a value is needed)")
    try:
        v = float(cell)
    except ValueError:
        raise error(f"{name} line {line}, column {column!r}: {cell!r} is not a number") from None
    if not math.isfinite(v):
        raise error(f"{name} line {line}, column {column!r}: {cell!r} is not a finite number")
    return v
