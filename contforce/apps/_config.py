"""Reading and validating a command's TOML config, before any work starts.

Errors are `ConfigError`s whose message names the offending key or value (the CLI
prints it on one line and exits with status 2).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np


class ConfigError(ValueError):
    """A bad config file, key or value; the message names it."""


def read_text(path: str | Path | None) -> str | None:
    """The text of a config file (None for no file), or a `ConfigError` naming it."""
    if path is None:
        return None
    try:
        return Path(path).read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"cannot read config {str(path)!r}: {getattr(error, 'strerror', None) or error}") from None


def parse_toml(text: str | None, source: str = "config") -> dict:
    """TOML text as a dict (empty for None), or a `ConfigError` naming `source`."""
    if text is None:
        return {}
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: not valid TOML: {error}") from None


class Tables(list):
    """The config type "a list of tables" (e.g. the spatial robot's `tendons`)."""


def check_type(where: str, value, kind: type):
    """`value` checked (and converted) as a `float` (finite), `int`, `bool`, `str`,
    `list` of floats or `Tables` (a list of tables); a `ConfigError` naming `where`
    otherwise."""
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if kind is Tables:
        if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
            raise ConfigError(f"{where} must be a list of tables, got {value!r}")
        return [dict(v) for v in value]
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where} must be finite, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return int(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if kind is list:
        if not isinstance(value, list):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        return [check_type(f"{where}[{i}]", v, float) for i, v in enumerate(value)]
    raise AssertionError(kind)


def table(where: str, value) -> dict:
    """A TOML table, or a `ConfigError`."""
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a table, got {value!r}")
    return dict(value)


def reject_unknown(where: str, tab: Mapping, allowed) -> None:
    """A `ConfigError` naming the first key of `tab` that is not `allowed`."""
    extra = [k for k in tab if k not in allowed]
    if extra:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"unknown key '{prefix}{extra[0]}' (allowed: {', '.join(sorted(allowed))})")


def matrix(where: str, value) -> list:
    """A symmetric positive-definite matrix given as a list of rows."""
    if not (isinstance(value, list) and value and all(isinstance(r, list) for r in value)):
        raise ConfigError(f"{where} must be a matrix (a list of rows), got {value!r}")
    rows = [[check_type(f"{where}[{i}][{j}]", v, float) for j, v in enumerate(r)]
            for i, r in enumerate(value)]
    arr = np.asarray(rows) if len({len(r) for r in rows}) == 1 else None
    if arr is None or arr.shape[0] != arr.shape[1]:
        raise ConfigError(f"{where} must be a square matrix")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
        raise ConfigError(f"{where} must be symmetric")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ConfigError(f"{where} is not positive definite") from None
    return rows
