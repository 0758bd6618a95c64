"""Force estimation from recorded data (`contforce estimate`).

A log is a CSV file with a header row naming the columns

    t (optional, s), x, y (m), theta (rad), tau1, tau2, ... (N m)

one row per measurement, in time order: the measured tip pose and actuator values
(one column per tendon); in general the model's measurement coordinates
(`log_columns(model)`; the spatial robot's: x, y, z (m), qw, qx, qy, qz (a unit
quaternion), T1…Tn (N)). Every problem is reported with its line number (the
header is line 1), and nothing is silently dropped: a missing column, a cell that is
not a number, a NaN or empty cell, or a time that does not increase is an error.
Columns beyond these are reported and not used. Values that cannot be SI (a log in
mm, mN m, degrees or milliseconds) are refused before any work (`check_plausible`).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import sys
from pathlib import Path

import numpy as np

from .. import (
    MATRIX_KEYS, Case, ConfigError, atomic_write, case_keys, check_case_value, check_row, check_treatment, matrix,
    parse_number, parse_robot, parse_toml, parse_uncertainty, build_model, model_entry, read_csv, read_text,
    reject_unknown, resolve_case, table)


class LogError(ValueError):
    """A bad log file; the message names the line and column."""


def log_columns(model) -> list[str]:
    """The columns a log of `model`'s measurements needs: its measurement's stored
    coordinates (the planar robot: x, y, theta, tau1…taun; the spatial robot: x, y, z,
    qw, qx, qy, qz (a unit quaternion, world <- body), T1…Tn)."""
    space = model.measurement_space
    try:
        return list(space.coordinate_names)
    except NotImplementedError as error:
        raise ConfigError(f"contforce estimate has no log layout for this model: {error}") from None


def read_log(path: str | Path, columns: list[str], space=None):
    """Read a log with the measurement `columns` (`log_columns(model)`). Returns `(t, z,
    extra)`: times (T,) or None, measurements z (T, m) in that order, SI units, and
    the names of unused columns. With `space` (the model's `measurement_space`), a
    row that is not a point of it (a quaternion that is not unit) is an error too."""
    name, header, rows = read_csv(path, LogError, ", ".join(["t", *columns]))
    needed = list(columns)
    missing = [c for c in needed if c not in header]
    if missing:
        raise LogError(f"{name}: missing column(s) {', '.join(repr(c) for c in missing)} in the header "
                       f"(needed: {', '.join(needed)}; optional: t)")
    use = (["t"] if "t" in header else []) + needed
    extra = [c for c in header if c not in use]
    index = [header.index(c) for c in use]
    data = []
    for line, row in enumerate(rows, start=2):
        check_row(name, line, row, header, LogError)
        data.append([parse_number(name, line, col, row[i], LogError) for col, i in zip(use, index)])
    if not data:
        raise LogError(f"{name}: no data rows after the header")
    data = np.asarray(data, dtype=float)
    if space is not None:
        start = 1 if "t" in header else 0
        errors = space.coordinate_errors(data[:, start:])
        if errors:
            row, what = errors[0]
            raise LogError(f"{name} line {row + 2}: {what}")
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


def check_plausible(name: str, t, z, columns: list[str], limits) -> None:
    """Refuse a log whose values cannot be in SI units (a `LogError` naming the column,
    the value and the likely unit mistake): `limits` `{column: (largest |value|,
    mistake)}` (the model entry's `log_limits`), and a time column whose median step
    exceeds 2 s (slower than any pose sensor: a log in milliseconds)."""
    for j, col in enumerate(columns):
        if col not in limits:
            continue
        limit, mistake = limits[col]
        row = int(np.argmax(np.abs(z[:, j])))
        if abs(z[row, j]) > limit:
            raise LogError(f"{name} line {row + 2}, column {col!r}: {z[row, j]!r} is beyond what the robot "
                           f"can reach or carry (|{col}| <= {limit:.4g} SI): {mistake}")
    if t is not None and len(t) > 1:
        step = float(np.median(np.diff(t)))
        if step > 2.0:
            raise LogError(f"{name}, column 't': the median time step is {step:g}, more than 2 s: a log in "
                           "milliseconds? t must be in seconds")


def read_setup(path, robot):
    """The `cf.calibration.SetupModel` of a calibration's `setup.toml` on `robot`."""
    from contforce.calibration import Setup, SetupModel

    raw = parse_toml(read_text(path), str(path))
    tab = table("setup", raw.get("setup"))
    reject_unknown("setup", tab, {"tension_scale", "frame_rotation", "frame_translation_m"})
    D = Setup(robot).frame_translation.shape[0]
    try:
        scale = np.asarray(tab.get("tension_scale", [1.0] * robot.num_actuators), dtype=float)
        R = np.asarray(tab.get("frame_rotation", np.eye(D).tolist()), dtype=float)
        t = np.asarray(tab.get("frame_translation_m", [0.0] * D), dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: setup values must be numbers") from None
    if scale.shape != (robot.num_actuators,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise ConfigError(f"{path}: setup.tension_scale must be {robot.num_actuators} positive numbers")
    if R.shape != (D, D) or t.shape != (D,) or not np.allclose(R.T @ R, np.eye(D), atol=1e-9) or np.linalg.det(R) < 0:
        raise ConfigError(f"{path}: setup.frame_rotation must be a {D}x{D} rotation and frame_translation_m {D} numbers")
    return SetupModel(Setup(robot, scale, R, t))


def estimate_from_log(robot, filt, z):
    """Run `filt` over measurements z (T, m); returns (F_mean, F_cov, ok) as NumPy."""
    import equinox as eqx
    import jax.numpy as jnp

    from contforce.estimation import run_filter

    steps = eqx.filter_jit(run_filter)(filt, robot, jnp.asarray(z))
    return np.asarray(steps.F_mean), np.asarray(steps.F_cov), np.asarray(steps.ok)


def write_estimates(path: Path, t, F_mean, F_cov, ok, names: tuple[str, ...]) -> None:
    """The estimates as CSV: `row, [t,]` the load components (`names`, the model's
    `load_names`), the covariance's upper triangle row by row (`var_Fx, cov_FxFy,
    var_Fy` for the planar robot), `ok` (SI: N, N²)."""
    d = len(names)
    pairs = [(i, j) for i in range(d) for j in range(i, d)]
    cov_names = [f"var_{names[i]}" if i == j else f"cov_{names[i]}{names[j]}" for i, j in pairs]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["row", *(["t"] if t is not None else []), *names, *cov_names, "ok"])
    for k in range(len(F_mean)):
        values = [F_mean[k, i] for i in range(d)] + [F_cov[k, i, j] for i, j in pairs]
        w.writerow([k, *([repr(float(t[k]))] if t is not None else []),
                    *(repr(float(v)) for v in values), int(ok[k])])
    atomic_write(Path(path), buf.getvalue())


# --- the `[robot]` and `[estimate]` tables of `contforce estimate` ---------------------------


@dataclasses.dataclass(frozen=True)
class EstimateConfig:
    robot: dict
    case: Case  # the filter and noise keys (scenario unused)
    source: str
    uncertainty: tuple[dict, ...] = ()  # the [[uncertainty.parameters]] tables
    static: dict | None = None  # the [static] table (`--static`), defaults filled


def parse_estimate_config(text: str | None, *, source: str = "config", filter: str | None = None) -> EstimateConfig:
    """Parse `[robot]` and `[estimate]` (the filter and noise keys of a sweep case; no
    grids) for `contforce estimate`; `filter` overrides `[estimate] filter`."""
    raw = parse_toml(text, source)
    reject_unknown("", raw, {"robot", "estimate", "uncertainty", "static"})
    robot = parse_robot(table("robot", raw.get("robot", {})))
    model = build_model(robot)
    keys = case_keys(robot)
    usable = [k for k in keys if k not in ("scenario", "converge_threshold_mN")]
    est = table("estimate", raw.get("estimate", {}))
    reject_unknown("estimate", est, {*usable, *MATRIX_KEYS})
    if filter is not None:
        est["filter"] = filter
    params = {}
    for key in keys:
        value = est.get(key, keys[key][1]) if key in usable else None
        if isinstance(value, list):
            raise ConfigError(f"estimate.{key}: a single value is needed here, got a list")
        params[key] = None if value is None else check_case_value(
            "--filter" if key == "filter" and filter is not None else f"estimate.{key}", key, value, keys)
    mats = {k: matrix(f"estimate.{k}", est[k]) if k in est else None for k in MATRIX_KEYS}
    case = resolve_case("estimate", params, mats, {}, robot, model)
    uncertainty = parse_uncertainty(raw.get("uncertainty"), model, truth=False)
    check_treatment("estimate", params, uncertainty)
    from ._static_estimate import parse_static_table

    return EstimateConfig(robot, case, text or "", uncertainty, parse_static_table(raw.get("static"), model))


def plot_estimates(path: Path, t, F_mean, F_cov, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from contforce import plot as cfp

    with plt.rc_context(cfp.STYLE):
        fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
        cfp.plot_force_estimates(ax, F_mean, F_cov, steps=t)
        if t is not None:
            ax.set_xlabel("t (s)")
        ax.set_title(title)
        ax.legend(loc="best", ncols=2)
        fig.savefig(path)
        plt.close(fig)


def _plot_profile(out: Path, robot, mean, cov, name: str) -> str | None:
    """A distributed load's last estimate along the backbone with its ±2σ band
    (`load_profile.png`); None for another load."""
    load = getattr(robot, "load", None)
    if not hasattr(load, "profile"):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from contforce import plot as cfp

    with plt.rc_context(cfp.STYLE):
        fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
        cfp.plot_load_profile(ax, load, mean, cov, length=float(robot.length_hint))
        ax.set_title(f"the last estimate of the load along the backbone, {name}")
        ax.legend(loc="best", ncols=3)
        fig.savefig(out / "load_profile.png")
        plt.close(fig)
    return "load_profile.png"


# --- the command ---

PARSER = dict(help="estimate the tip force from a recorded log (CSV)",
        description="Run a force filter over recorded measurements. LOG.csv has a header "
        "naming the columns x, y, theta, tau1, tau2 (SI units: m, rad, N m) and optionally "
        "t (s), one row per measurement in time order.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.csv")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--filter", default=None,
                     help="paper, recursive, iterated, unscented, window or adaptive (default: [estimate] "
                     "filter in the config, else paper)")
    p.add_argument("--config", default=None, metavar="CONFIG.toml",
                     help="[robot] and [estimate] tables: the robot and the filter's noise keys")
    p.add_argument("--static", action="store_true",
                     help="LOG.csv is a static log (the format of contforce calibrate): one load estimate per "
                     "configuration (its batch MAP; where it acts: [static] candidates, else the log's load_s), "
                     "checked against the log's known load if it gives one")
    p.add_argument("--setup", default=None, metavar="SETUP.toml",
                     help="a calibration's setup.toml (contforce calibrate): the log's tensions are scaled and its "
                     "poses are in that sensor frame; the force is estimated in the robot's base frame")


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .. import (atomic_write, build_filter, build_model, check_out_dir, sensor_covariance, treated_filter,
                    uncertain_models)

    config = parse_estimate_config(read_text(args.config), source=args.config or "", filter=args.filter)
    robot = build_model(config.robot)
    model = robot if args.setup is None else read_setup(args.setup, robot)
    if getattr(args, "static", False):
        return _run_static(args, config, robot, model)
    columns = log_columns(model)
    t, z, extra = read_log(args.log, columns, robot.measurement_space)
    entry = model_entry(config.robot.get("model", "planar"))
    if entry.log_limits is not None:
        limits = dict(entry.log_limits(robot))
        if model is not robot:  # positions in the sensor's frame: its offset added to their reach
            shift = float(np.linalg.norm(np.asarray(model.setup.frame_translation)))
            limits = {c: (v + shift if c not in robot.actuator_names else v, m) for c, (v, m) in limits.items()}
        check_plausible(str(args.log), t, z, columns, limits)
    if extra:
        print(f"contforce: note: not using column(s) {', '.join(extra)} of {args.log}", file=sys.stderr)
    out = check_out_dir(args.out)
    case = config.case
    Q = sensor_covariance(config.robot, case.params, case.sensor_covariance, robot)
    models = uncertain_models(model, config.uncertainty)
    treatment = case.params.get("parameters", "nominal")
    filt = treated_filter(build_filter(case.params, Q / case.params["average"], models.nominal, case.Sigma_F),
                          case.params, models)
    model = models.for_treatment(treatment)
    F_mean, F_cov, ok = estimate_from_log(model, filt, z)
    # estimated parameters are written after the load (as δ of their coordinates); considered ones never move
    names = model.load_names if treatment == "estimate" else robot.load_names
    F_mean, F_cov = F_mean[:, :len(names)], F_cov[:, :len(names), :len(names)]
    out.mkdir(parents=True, exist_ok=True)
    write_estimates(out / "estimates.csv", t, F_mean, F_cov, ok, names)
    atomic_write(out / "config.json", json.dumps(
        {"log": str(args.log), "robot": config.robot, "estimate": case.params,
         **({"sensor_covariance": case.sensor_covariance} if case.sensor_covariance else {}),
        **({"uncertainty": {"parameters": list(config.uncertainty)}} if config.uncertainty else {})},
        indent=2) + "\n")
    d = robot.load_dim
    plot_estimates(out / "estimates.png", t, F_mean[:, :d], F_cov[:, :d, :d],
                   f"{case.params['filter']} filter on {Path(args.log).name}")
    profile = _plot_profile(out, robot, F_mean[-1, :d], F_cov[-1, :d, :d], Path(args.log).name)
    sd = np.sqrt(F_cov[-1].diagonal()) * 1e3
    print(f"contforce: {len(z)} rows, filter {case.params['filter']!r}, {int((~ok).sum())} failed steps")
    final = ", ".join(f"{name} = {F_mean[-1, i] * 1e3:.2f} ± {sd[i]:.2f} mN" for i, name in enumerate(robot.load_names))
    print(f"  final force estimate: {final} (1σ)")
    if treatment == "estimate":
        final = ", ".join(f"{name} = {F_mean[-1, d + i]:.4g} ± {sd[d + i] * 1e-3:.2g}"
                          for i, name in enumerate(names[d:]))
        print(f"  the parameters' estimated change from their prior mean: {final}")
    print(f"contforce: wrote {out}/estimates.csv and {out}/estimates.png" + (f" and {profile}" if profile else ""))
    return 0


def _run_static(args, config: EstimateConfig, robot, model) -> int:
    """`contforce estimate --static`."""
    import json

    from .. import atomic_write, check_out_dir, sensor_covariance
    from .._static_log import read_static_log
    from ._static_estimate import print_static_summary, static_estimates, write_static_estimates

    if config.uncertainty:
        raise ConfigError("contforce estimate --static: [uncertainty] is for the filters; a static estimate uses "
                          "the (calibrated) robot as it is")
    entry = model_entry(config.robot.get("model", "planar"))
    limits = entry.log_limits(robot) if entry.log_limits is not None else None
    data, extra = read_static_log(args.log, robot, limits=limits)
    if extra:
        print(f"contforce: note: not using column(s) {', '.join(extra)} of {args.log}", file=sys.stderr)
    out = check_out_dir(args.out)
    Q = sensor_covariance(config.robot, config.case.params, config.case.sensor_covariance, robot)
    rows = static_estimates(model, robot, data, Q, config.static)
    out.mkdir(parents=True, exist_ok=True)
    write_static_estimates(out / "static_estimates.csv", rows, robot.load_names)
    atomic_write(out / "config.json", json.dumps(
        {"log": str(args.log), "robot": config.robot, "estimate": config.case.params, "static": config.static},
        indent=2) + "\n")
    print_static_summary(rows, robot.load_names)
    print(f"contforce: wrote {out}/static_estimates.csv")
    return 0 if all(r["ok"] for r in rows) else 1
