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
