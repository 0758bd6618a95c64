"""`contforce calibrate`: a robot's uncertain parameters from a static log.

    [robot]        the nominal robot, as for `contforce sweep` (its sensor: what the
                   log measures, e.g. sensor = "shape" with sensor_at)
    [calibration]  the noise of one row (the model's sensor σ keys), load_frame,
                   threshold, max_steps, and [[calibration.parameters]] tables:
                   { kind = "stiffness_scale", sigma = 0.5 }, { kind = "tendon_angle",
                   tendon = 1, sigma_deg = 30 }, { kind = "sensor_frame" }, …, and
                   optionally [[calibration.per_configuration]] tables (the same
                   kinds but the sensor frame): each configuration its own value

Writes to DIR: `robot.toml` (the calibrated `[robot]` table, usable as it is by
`sweep`, `estimate` and `sensors`), `setup.toml` (the tension scales and the sensor
frame, for `contforce estimate --setup`), `parameters.csv` (each parameter's prior,
value and σ), `correlation.csv`, `calibration.json` (convergence, residuals, the
identifiability report), `residuals.csv`, `backbones.png` and `residuals.png`; with
per-configuration parameters `nuisance.csv` (each configuration's value and σ).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

from .. import (
    PARAMETER_KEYS, ConfigError, atomic_write, build_model, check_out_dir, check_type, model_entry, parameter,
    parse_parameter_tables, parse_robot, parse_toml, read_text, reject_unknown, table)
from .._static_log import read_static_log

CALIBRATION_KEYS = {
    "load_frame": (str, "base", "frame of a known load in the log: base or sensor"),
    "threshold": (float, 1.0, ("a direction of the parameters is not identifiable when the data's information "
                               "along it (prior-whitened) is below this")),
    "max_steps": (int, 100, "Levenberg–Marquardt steps at most"),
    "parameters": (list, None, "[[calibration.parameters]] tables, each with a kind: " + ", ".join(PARAMETER_KEYS)),
    "per_configuration": (list, None, ("[[calibration.per_configuration]] tables (the kinds of "
                                       "[[calibration.parameters]] but sensor_frame): a nuisance with its own value "
                                       "in every configuration under the table's prior, e.g. a tension scale per day "
                                       "with a tight sigma")),
}


@dataclasses.dataclass(frozen=True)
class CalibrationConfig:
    robot: dict
    keys: dict  # the [calibration] keys, defaults filled
    sensor: dict  # the model's sensor σ keys
    parameters: list  # the validated parameter tables
    per_configuration: list = dataclasses.field(default_factory=list)  # the validated nuisance tables


def parse_calibration_config(text: str | None, source: str = "config") -> CalibrationConfig:
    """Validate `[robot]` and `[calibration]` before any work (a `ConfigError` naming the
    key)."""
    raw = parse_toml(text, source)
    reject_unknown("", raw, {"robot", "calibration"})
    robot = parse_robot(table("robot", raw.get("robot", {})))
    entry = model_entry(robot.get("model", "planar"))
    cal = table("calibration", raw.get("calibration", {}))
    reject_unknown("calibration", cal, {*CALIBRATION_KEYS, *entry.sensor_keys})
    keys = {}
    for k, (kind, default, _) in CALIBRATION_KEYS.items():
        if k in ("parameters", "per_configuration"):
            continue
        keys[k] = check_type(f"calibration.{k}", cal.get(k, default), kind)
    if keys["load_frame"] not in ("base", "sensor"):
        raise ConfigError(f"calibration.load_frame must be base or sensor, got {keys['load_frame']!r}")
    if keys["max_steps"] < 1:
        raise ConfigError(f"calibration.max_steps must be >= 1, got {keys['max_steps']}")
    sensor = {k: check_type(f"calibration.{k}", cal.get(k, d), kind) for k, (kind, d, _) in entry.sensor_keys.items()}
    for k, v in sensor.items():
        if v <= 0:
            raise ConfigError(f"calibration.{k} must be positive, got {v!r}")
    specs = cal.get("parameters")
    if not isinstance(specs, list) or not specs or not all(isinstance(s, dict) for s in specs):
        raise ConfigError("calibration.parameters must list the parameters to calibrate, e.g. "
                          "[[calibration.parameters]] kind = \"stiffness_scale\" sigma = 0.5")
    model = build_model(robot)
    params = parse_parameter_tables("calibration.parameters", specs, model)
    per = []
    if cal.get("per_configuration") is not None:
        per = parse_parameter_tables("calibration.per_configuration", cal["per_configuration"], model)
        for i, v in enumerate(per):
            if v["kind"] == "sensor_frame":
                raise ConfigError(f"calibration.per_configuration[{i}]: the sensor frame is shared by every "
                                  "configuration (list it in [[calibration.parameters]])")
    return CalibrationConfig(robot, keys, sensor, params, per)


# --- what is written ---------------------------------------------------------------------------


def calibrated_robot_table(robot: dict, fit) -> dict:
    """The `[robot]` table of the calibrated model: the nominal table with the changed
    stiffness (Young's or the shear modulus), tendons and scaled fields."""
    out = dict(robot)
    model0, model = fit.nominal.model, fit.model
    values = {n: v for n, v, _ in fit.values()}
    spatial = hasattr(model, "K_bt")
    if "bending_stiffness_scale" in values or "torsion_stiffness_scale" in values:
        if spatial:
            E0, G0 = float(model0.youngs_modulus), float(model0.shear_modulus)
            out["youngs_modulus"] = E0 * values.get("bending_stiffness_scale", 1.0)
            out["shear_modulus"] = G0 * values.get("torsion_stiffness_scale", 1.0)
            out.pop("poisson_ratio", None)
        else:
            out["youngs_modulus"] = float(robot.get("youngs_modulus", model0.youngs_modulus)) * values[
                "bending_stiffness_scale"]
    if spatial and any(n.startswith("tendon") for n in values):
        out["tendons"] = [_tendon_table(t) for t in model.tendons]
    for name, v in values.items():
        field = name[:-len("_scale")] if name.endswith("_scale") else None
        if field and field in robot and not name.startswith(("tension", "bending", "torsion")):
            out[field] = float(robot[field]) * v
    if "friction_loss" in values:  # one μ for every tendon (the config's friction_loss)
        out["disc_friction"] = float(values["friction_loss"])
    if any(n.startswith("precurvature") for n in values):
        out["precurvature"] = [float(x) for x in np.asarray(model.precurvature)]
    if any(n.startswith("gravity_tilt") for n in values):
        out["gravity"] = [float(x) for x in np.asarray(model.gravity)]
    return out


def _tendon_table(tendon) -> dict:
    r = tendon.routing
    spec = ({"kind": "helical", "offset": float(r.offset), "phase_deg": math.degrees(float(r.phase)),
             "rate": float(r.rate)} if hasattr(r, "phase")
            else {"kind": "straight", "offset": [float(x) for x in np.asarray(r.offset)]})
    if tendon.end is not None:
        spec["end"] = float(tendon.end)
    return spec


def _toml(tables: dict) -> str:
    import tomli_w

    return tomli_w.dumps(tables)


def _display(name: str, value: float, sigma: float) -> tuple[str, float, float]:
    """A coordinate in the units a person reads: angles in deg, lengths in mm."""
    if name.endswith("_angle") or name.startswith("frame_r"):
        return "deg", math.degrees(value), math.degrees(sigma)
    if name.startswith("frame_"):
        return "mm", value * 1e3, sigma * 1e3
    return "", value, sigma


def write_outputs(out: Path, config: CalibrationConfig, data, fit) -> None:
    import matplotlib

    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "robot.toml", _toml({"robot": calibrated_robot_table(config.robot, fit)}))
    setup = fit.setup
    atomic_write(out / "setup.toml", _toml({"setup": {
        "tension_scale": np.asarray(setup.tension_scale).tolist(),
        "frame_rotation": np.asarray(setup.frame_rotation).tolist(),
        "frame_translation_m": np.asarray(setup.frame_translation).tolist()}}))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["name", "unit", "prior_mean", "prior_sigma", "value", "sigma"])
    prior_mean, prior_sigma = np.asarray(fit.prior_mean), np.asarray(fit.prior_sigma)
    for k, (name, v, s) in enumerate(fit.values()):
        unit, dv, ds = _display(name, v, s)
        pm, ps = prior_mean[k], prior_sigma[k]
        if name.endswith("_scale"):
            pm = math.exp(pm)  # the prior's σ stays on the log scale (relative)
        else:
            _, pm, ps = _display(name, pm, ps)
        w.writerow([name, "scale (prior σ on its log)" if name.endswith("_scale") else unit,
                    *(repr(float(x)) for x in (pm, ps, dv, ds))])
    atomic_write(out / "parameters.csv", buf.getvalue())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["", *fit.names])
    for name, row in zip(fit.names, np.asarray(fit.correlation)):
        w.writerow([name, *(f"{v:.6f}" for v in row)])
    atomic_write(out / "correlation.csv", buf.getvalue())
    atomic_write(out / "calibration.json", json.dumps(report(fit, data), indent=2) + "\n")
    _write_residuals(out / "residuals.csv", fit, data)
    if fit.nuisance_names:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["config", *(f"{n}{suffix}" for n in fit.nuisance_names for suffix in ("", "_sigma"))])
        for lab, values in zip(data.labels, fit.nuisance_values()):
            w.writerow([lab, *(repr(float(x)) for _, v, sig in values for x in (v, sig))])
        atomic_write(out / "nuisance.csv", buf.getvalue())
    save_figures(out, fit, data)


def save_figures(out: Path, fit, data) -> None:
    """`backbones.png` (measured points and the calibrated model's prediction, in the
    sensor frame) and `residuals.png` (each point's residual distance)."""
    import matplotlib.pyplot as plt

    from contforce import plot as cfp

    three = np.asarray(fit.setup.frame_translation).shape[0] == 3
    fig, ax = cfp.figure_3d() if three else cfp.figure(figsize=(5.5, 5), layout="constrained")
    with plt.rc_context(cfp.STYLE):
        cfp.plot_calibration_points(ax, fit, data)
        ax.set_title("measured (dots) and calibrated model (lines), sensor frame")
        ax.legend(loc="upper left", fontsize=7, title="configuration")
        fig.savefig(out / "backbones.png")
    plt.close(fig)
    fig, ax = cfp.figure(figsize=(6.5, 3.6), layout="constrained")
    with plt.rc_context(cfp.STYLE):
        cfp.plot_calibration_residuals(ax, fit, data)
        ax.set_title(f"residuals after calibration (pooled {float(fit.rmse) * 1e3:.2f} mm RMS per coordinate)")
        ax.legend(loc="best", fontsize=7, ncols=2, title="configuration")
        fig.savefig(out / "residuals.png")
    plt.close(fig)


def report(fit, data) -> dict:
    """What `calibration.json` holds."""
    from contforce import RESULTS

    return {
        "result": RESULTS[fit.result] if not bool(fit.ok) else "successful",
        "num_steps": int(fit.num_steps),
        "rows": data.num_rows, "configurations": data.num_configs,
        "rmse_mm": float(fit.rmse) * 1e3,
        "config_rmse_mm": {str(lab): float(v) * 1e3 for lab, v in zip(data.labels, np.asarray(fit.config_rmse))},
        "chi2": float(fit.chi2),
        "information": [float(v) for v in np.asarray(fit.information)],
        "not_identifiable": fit.unidentifiable(),
    }


def _write_residuals(path, fit, data):
    res = np.asarray(fit.residuals)
    names = list(fit.model.output_space.coordinate_names)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["row", "config", *names])
    for i in range(res.shape[0]):
        w.writerow([i, data.labels[data.index[i]], *("" if np.isnan(v) else repr(float(v)) for v in res[i])])
    atomic_write(path, buf.getvalue())


def print_summary(fit, data, stream=None) -> None:
    stream = sys.stdout if stream is None else stream
    print(f"contforce: calibrated {len(fit.names)} coordinates from {data.num_rows} rows of "
          f"{data.num_configs} configurations in {int(fit.num_steps)} steps", file=stream)
    print(f"  {'parameter':<26} {'value':>12} {'± σ':>10}", file=stream)
    for name, v, s in fit.values():
        unit, dv, ds = _display(name, v, s)
        print(f"  {name:<26} {dv:>12.5g} {ds:>10.3g} {unit}", file=stream)
    print(f"  pooled residual: {float(fit.rmse) * 1e3:.3f} mm RMS per coordinate", file=stream)
    for d in fit.unidentifiable():
        combo = " ".join(f"{w:+.2f}·{n}" for n, w in d.items())
        print(f"  not identifiable from these data: {combo} (the prior decides this combination)", file=stream)


# --- the command ---

PARSER = dict(help="calibrate a robot's parameters from a static log (CSV)",
              description="Fit a robot's uncertain parameters (stiffness, tendon routing, tension scales, the "
              "sensor frame) to static measurements: the MAP, its Laplace covariance and which parameter "
              "combinations the data cannot separate.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.csv", help="the static log (config, T1…Tn, x1, y1, z1, …)")
    p.add_argument("--config", required=True, metavar="CAL.toml", help="[robot] and [calibration] tables")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")


def run(args: argparse.Namespace) -> int:
    from contforce import calibration as cal

    config = parse_calibration_config(read_text(args.config), source=args.config)
    model = build_model(config.robot)
    entry = model_entry(config.robot.get("model", "planar"))
    limits = entry.log_limits(model) if entry.log_limits is not None else None
    data, extra = read_static_log(args.log, model, load_frame=config.keys["load_frame"], limits=limits)
    if extra:
        print(f"contforce: note: not using column(s) {', '.join(extra)} of {args.log}", file=sys.stderr)
    out = check_out_dir(args.out)
    Q = np.diag(np.square(entry.sensor_sigmas(config.sensor, model)))
    params = [parameter(v, model) for v in config.parameters]
    per = [parameter(v, model) for v in config.per_configuration]
    try:
        data.check(model, "contforce calibrate")
    except ValueError as error:
        raise ConfigError(str(error)) from None
    print(f"contforce: calibrating {len(params)} parameters of the {entry.name} robot (compiling the first time: "
          "about a minute)", file=sys.stderr)
    fit = cal.calibrate(model, data, params, Q, per_configuration=per, max_steps=config.keys["max_steps"],
                        threshold=config.keys["threshold"])
    write_outputs(out, config, data, fit)
    print_summary(fit, data)
    print(f"contforce: wrote {out}/robot.toml, parameters.csv, calibration.json and the figures; "
          f"`contforce estimate LOG.csv --config {out}/robot.toml --setup {out}/setup.toml` filters with them")
    if not bool(fit.ok):
        from contforce import RESULTS

        print(f"contforce: the calibration failed: {RESULTS[fit.result]}", file=sys.stderr)
        return 1
    return 0
