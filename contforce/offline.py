"""Force estimation from recorded data (`contforce estimate`).

A log is a CSV file with a header row naming the columns

    t (optional, s), x, y (m), theta (rad), tau1, tau2, ... (N m)

one row per measurement, in time order: the measured tip pose and actuator values
(one column per tendon). Every problem is reported with its line number (the
header is line 1), and nothing is silently dropped: a missing column, a cell that is
not a number, a NaN or empty cell, or a time that does not increase is an error.
Columns beyond these are reported and not used.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np


class LogError(ValueError):
    """A bad log file; the message names the line and column."""


def log_columns(num_tendons: int = 2) -> list[str]:
    return ["x", "y", "theta", *(f"tau{i + 1}" for i in range(num_tendons))]


def read_log(path: str | Path, num_tendons: int = 2):
    """Read a log. Returns `(t, z, extra)`: times (T,) or None, measurements z (T,
    3+n) = [x, y, θ, τ1…τn] in SI units, and the names of unused columns."""
    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as error:
        raise LogError(f"cannot read log {name!r}: {getattr(error, 'strerror', None) or error}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not any(c.strip() for c in rows[0]):
        raise LogError(f"{name}: empty file; the first line must be a header naming the columns "
                       f"{', '.join(['t', *log_columns(num_tendons)])}")
    header = [c.strip() for c in rows[0]]
    needed = log_columns(num_tendons)
    missing = [c for c in needed if c not in header]
    if missing:
        raise LogError(f"{name}: missing column(s) {', '.join(repr(c) for c in missing)} in the header "
                       f"(needed: {', '.join(needed)}; optional: t)")
    dup = next((c for c in header if header.count(c) > 1 and c), None)
    if dup is not None:
        raise LogError(f"{name}: column {dup!r} appears twice in the header")
    use = (["t"] if "t" in header else []) + needed
    extra = [c for c in header if c not in use]
    index = [header.index(c) for c in use]
    data = []
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            raise LogError(f"{name} line {line}: empty row")
        if len(row) != len(header):
            raise LogError(f"{name} line {line}: {len(row)} cells, but the header has {len(header)}")
        values = []
        for col, i in zip(use, index):
            cell = row[i].strip()
            try:
                v = float(cell)
            except ValueError:
                raise LogError(f"{name} line {line}, column {col!r}: {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise LogError(f"{name} line {line}, column {col!r}: {cell!r} is not a finite number")
            values.append(v)
        data.append(values)
    if not data:
        raise LogError(f"{name}: no data rows after the header")
    data = np.asarray(data, dtype=float)
    t = None
    if "t" in header:
        t = data[:, 0]
        data = data[:, 1:]
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise LogError(f"{name} line {i + 2}: t = {t[i]!r} does not come after the previous row's "
                           f"t = {t[i - 1]!r}; rows must be in increasing time order")
    return t, data, extra


def estimate_from_log(robot, filt, z):
    """Run `filt` over measurements z (T, m); returns (F_mean, F_cov, ok) as NumPy."""
    import equinox as eqx
    import jax.numpy as jnp

    from .estimation import run_filter

    steps = eqx.filter_jit(run_filter)(filt, robot, jnp.asarray(z))
    return np.asarray(steps.F_mean), np.asarray(steps.F_cov), np.asarray(steps.ok)


def write_estimates(path: Path, t, F_mean, F_cov, ok) -> None:
    """The estimates as CSV: `row, [t,] Fx, Fy, var_Fx, cov_FxFy, var_Fy, ok` (SI: N, N²)."""
    from .sweep._store import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["row", *(["t"] if t is not None else []), "Fx", "Fy", "var_Fx", "cov_FxFy", "var_Fy", "ok"])
    for i in range(len(F_mean)):
        w.writerow([i, *([repr(float(t[i]))] if t is not None else []),
                    *(repr(float(v)) for v in (F_mean[i, 0], F_mean[i, 1], F_cov[i, 0, 0], F_cov[i, 0, 1],
                                               F_cov[i, 1, 1])), int(ok[i])])
    atomic_write(Path(path), buf.getvalue())


def plot_estimates(path: Path, t, F_mean, F_cov, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import plot as cfp

    with plt.rc_context(cfp.STYLE):
        fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
        cfp.plot_force_estimates(ax, F_mean, F_cov, steps=t)
        if t is not None:
            ax.set_xlabel("t (s)")
        ax.set_title(title)
        ax.legend(loc="best", ncols=2)
        fig.savefig(path)
        plt.close(fig)
