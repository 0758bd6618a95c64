"""`contforce sensors`: a sensor-accuracy study from a TOML config.

    [robot]   as for `contforce sweep`, any registered model
    [sensors] the keys of `study_keys(robot)` below (every one documented in the
              README): named by the model's entry (its actuator key, its sensor σ
              keys, its `study` defaults), so a new model needs no code here
    [uncertainty] optional: the robot's uncertain parameters (the
              `[[uncertainty.parameters]]` tables of `contforce sweep`), for the
              bound with them unknown under their priors

Writes to DIR: `sensitivities.csv` (which sensor improvement buys most: the bound's
gradient and elasticity for every sensor, and a filter's Monte Carlo RMSE gradient
through the filter and the solver), `bound_map.csv` (worst/best-direction force σ,
the least observable direction and the required pose accuracy over a grid of
two actuators),
`allocation.csv` (the optimal split of the sensor budget), `directions.csv`, with
`[uncertainty]` `nuisance.csv` (the bound with the parameters unknown: what each
parameter's uncertainty costs and which prior σ to shrink first), the resolved
`config.json` and plots of each.
"""

from __future__ import annotations

import argparse
import dataclasses
import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from .. import (
    FILTERS, ConfigError, atomic_write, build_model, check_out_dir, check_type, model_entry, parameter, parse_robot,
    parse_toml, parse_uncertainty, reject_unknown, table)

# Units of the config keys, by the suffix of their names: SI per config unit.
UNITS = {"mm": 1e-3, "deg": math.pi / 180, "mNm": 1e-3, "mN": 1e-3, "N": 1.0, "Nm": 1.0}


def _unit(key: str) -> tuple[str, float]:
    unit = key.rsplit("_", 1)[-1]
    return unit, UNITS[unit]


def study_keys(robot: dict) -> dict:
    """The `[sensors]` keys for the model a validated `[robot]` dict names: `{key:
    (type, default, meaning)}`. The actuator keys are named by the model's entry
    (`tau_mNm` for the planar robot, `tension_N` for the spatial one), the sensor σ
    keys are the model's case keys."""
    entry = model_entry(robot.get("model", "planar"))
    model = build_model(robot)
    st = entry.study
    pre, unit, _ = st["actuation"]
    lo1, lo2 = st["grid"]
    return {
        f"{pre}_{unit}": (list, st["configuration"], f"the configuration studied: {pre} per actuator ({unit})"),
        "force_mN": (list, [0.0] * model.load_dim, "the load there (mN)"),
        **entry.sensor_keys,
        "measurements": (int, 100, "independent measurements at a configuration (the paper's better sensor: 100)"),
        "target_force_sigma_mN": (float, 5.0, "force σ to resolve in every direction (mN)"),
        "grid_actuators": (list, [1, 2], ("the two actuators (1-based) the workspace map varies; the others are "
                                          "held at the studied configuration")),
        f"grid_{pre}1_{unit}": (list, lo1, f"range of the first grid actuator's {pre} ({unit})"),
        f"grid_{pre}2_{unit}": (list, lo2, f"range of the second grid actuator's {pre} ({unit})"),
        "grid_points": (int, st["grid_points"], "grid points per axis"),
        "cost_weights": (list, None, "cost of each sensor σ at its given value (default 1 each); cost ∝ w/σ²"),
        f"allocation_{pre}_{unit}": (list, st["allocation"],
                                     f"configurations whose mean worst force σ the allocation minimises ({unit})"),
        "mc_filter": (str, "paper", "filter for the Monte Carlo RMSE sensitivity"),
        "mc_scenario": (str, st["mc_scenario"], "scenario for it: " + " or ".join(map(repr, entry.scenarios))),
        "mc_trials": (int, st.get("mc_trials", 32), "trials for it (0 skips it)"),
    }


def sensor_layout(robot: dict, model) -> list[str]:
    """The sensor σ key that sets each tangent component of the measurement (read
    off the model entry's `sensor_sigmas` by doubling each key in turn)."""
    entry = model_entry(robot.get("model", "planar"))
    values = {k: v[1] for k, v in entry.sensor_keys.items()}
    base = np.asarray(entry.sensor_sigmas(values, model))
    layout = [None] * len(base)
    for key in entry.sensor_keys:
        bumped = np.asarray(entry.sensor_sigmas({**values, key: 2 * values[key]}, model))
        for i in np.flatnonzero(bumped != base):
            layout[i] = key
    assert None not in layout, "every measurement component has a sensor key"
    return layout


def parse_sensor_config(text: str | None, source: str = "config") -> dict:
    raw = parse_toml(text, source)
    reject_unknown("", raw, {"robot", "sensors", "uncertainty"})
    robot = parse_robot(table("robot", raw.get("robot", {})))
    entry = model_entry(robot.get("model", "planar"))
    if entry.sensor_sigmas is None or not entry.study:
        raise ConfigError(f"robot.model: contforce sensors needs the sensor σ keys and study defaults of the model, "
                          f"which {robot.get('model', 'planar')!r} does not register")
    model = build_model(robot)
    if any(name.startswith("M") for name in model.load_names):
        raise ConfigError(f"robot.load: contforce sensors studies a force (its worst-direction σ in N); the load "
                          f"{list(model.load_names)} mixes forces and moments, whose directions have no common scale")
    keys = study_keys(robot)
    pre, unit, _ = entry.study["actuation"]
    act, grid1, grid2, alloc = f"{pre}_{unit}", f"grid_{pre}1_{unit}", f"grid_{pre}2_{unit}", f"allocation_{pre}_{unit}"
    n, d, m = model.num_actuators, model.load_dim, model.measurement_space.dim
    sens = table("sensors", raw.get("sensors", {}))
    reject_unknown("sensors", sens, keys)
    cfg = {}
    for key, (kind, default, _) in keys.items():
        value = sens.get(key, default)
        where = f"sensors.{key}"
        if value is None:
            cfg[key] = None
            continue
        if key == alloc:
            if not (isinstance(value, list) and value and all(isinstance(r, list) for r in value)):
                raise ConfigError(f"{where} must be a list of {pre} vectors, got {value!r}")
            cfg[key] = [check_type(f"{where}[{i}]", r, list) for i, r in enumerate(value)]
            if any(len(r) != n for r in cfg[key]):
                raise ConfigError(f"{where}: every {pre} vector needs {n} values")
            continue
        if key == "grid_actuators":
            if not (isinstance(value, list) and len(value) == 2 and all(isinstance(i, int) for i in value)
                    and all(1 <= i <= n for i in value) and value[0] != value[1]):
                raise ConfigError(f"{where} must be two different actuator numbers from 1 to {n}, got {value!r}")
            cfg[key] = list(value)
            continue
        value = check_type(where, value, kind)
        if kind in (int, float) and key != "mc_trials" and value <= 0:
            raise ConfigError(f"{where} must be positive, got {value!r}")
        if key == "mc_trials" and value < 0:
            raise ConfigError(f"{where} must be non-negative, got {value!r}")
        cfg[key] = value
    lengths = {act: n, "force_mN": d, grid1: 2, grid2: 2, "cost_weights": m}
    for key, size in lengths.items():
        if cfg[key] is not None and len(cfg[key]) != size:
            raise ConfigError(f"sensors.{key} must have {size} values, got {len(cfg[key])}")
    if cfg["cost_weights"] is not None and min(cfg["cost_weights"]) <= 0:
        raise ConfigError("sensors.cost_weights must be positive")
    if n < 2:
        raise ConfigError("contforce sensors maps the workspace over two actuators: the robot needs at least 2")
    for key in (grid1, grid2):
        if cfg[key][1] <= cfg[key][0]:
            raise ConfigError(f"sensors.{key} must be [low, high] with low < high")
    if cfg["grid_points"] < 2:
        raise ConfigError("sensors.grid_points must be at least 2")
    if cfg["mc_filter"] not in FILTERS:
        raise ConfigError(f"sensors.mc_filter must be one of {', '.join(FILTERS)}, got {cfg['mc_filter']!r}")
    if cfg["mc_scenario"] not in entry.scenarios:
        raise ConfigError(f"sensors.mc_scenario must be one of {', '.join(entry.scenarios)}, "
                          f"got {cfg['mc_scenario']!r}")
    uncertainty = parse_uncertainty(raw.get("uncertainty"), model, truth=False)
    return {"robot": robot, "sensors": cfg, **({"uncertainty": {"parameters": list(uncertainty)}} if uncertainty else {})}


def _csv(path: Path, header, rows) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in r])
    atomic_write(path, buf.getvalue())


def _bound_rows(kind: str, d: int) -> list[str]:
    """Row names of `directions.csv` for d principal directions, smallest first."""
    first, last = ("best", "worst") if kind == "bound" else ("max", "min")
    if d == 1:  # a force of known direction: one σ
        return [kind]
    return [f"{kind}_{first}"] + [f"{kind}_{i + 1}" for i in range(1, d - 1)] + [f"{kind}_{last}"]


def run_sensor_study(config: dict, out: str | Path, echo=print) -> dict:
    """Run `contforce sensors` for a parsed config (`parse_sensor_config`) into `out`:
    the CSV files, `config.json` and the plots; returns the results as a dict."""
    out = check_out_dir(out)
    st = _study(config)
    grid = _jacobian_map(st)
    dirs, sens, req, rows, mc_value = _at_configuration(st, grid, config)
    out.mkdir(parents=True, exist_ok=True)
    _write_sensitivities(out, st, dirs, rows)
    rmap = _write_map(out, st, grid)
    alloc, alloc_rows = _write_allocation(out, st, grid)
    nuisance = _write_nuisance(out, st, config) if "uncertainty" in config else None
    atomic_write(out / "config.json", json.dumps(config, indent=2) + "\n")
    s, act_names = st.s, st.robot.actuator_names
    labels = [f"{act_names[grid.ia]} ({st.a_unit})", f"{act_names[grid.ib]} ({st.a_unit})", 1 / st.a_si]
    from ._sensor_plots import plots as _plots

    _plots(out, st.robot, st.tau, st.F, dirs, rows, (grid.t1, grid.t2), labels, grid.bmap, rmap, alloc_rows, alloc,
           s, st.pose_keys, st.entry.study.get("draw"))
    _summary(echo, st, dirs, sens, req, rmap, alloc, grid.failed, nuisance)
    return dict(worst=float(sens.worst_sigma), sensitivities=rows, required=req, mc_value=mc_value,
                allocation=alloc, map=grid.bmap, rmap=rmap, grid=(grid.t1, grid.t2), failed_grid=grid.failed,
                nuisance=nuisance)


@dataclasses.dataclass(frozen=True)
class _Study:
    """What every part of the study needs, from the config."""

    robot: object
    entry: object
    s: dict  # the [sensors] table
    pre: str  # the actuation's config name (tau, tension)
    a_unit: str
    a_si: float
    N: int  # measurements averaged
    layout: list
    sig1: np.ndarray  # the σ of one measurement, SI
    display: list  # (name, unit, SI -> unit) of each sensor
    sig: object  # the σ of the N-measurement mean
    tau: object
    F: object
    target: float
    pose_keys: list

    @property
    def m(self) -> int:
        return len(self.sig1)


def _study(config) -> _Study:
    import jax.numpy as jnp

    from contforce import analysis as an

    s = config["sensors"]
    entry = model_entry(config["robot"].get("model", "planar"))
    robot = build_model(config["robot"])
    pre, a_unit, a_si = entry.study["actuation"]
    layout = sensor_layout(config["robot"], robot)
    sig1 = np.asarray(entry.sensor_sigmas({k: s[k] for k in entry.sensor_keys}, robot), dtype=float)
    names = an.sensor_names(robot)
    display = [(names[i], *_display_unit(layout[i])) for i in range(len(sig1))]
    k_pose = robot.output_space.dim
    return _Study(robot, entry, s, pre, a_unit, a_si, s["measurements"], layout, sig1, display,
                  jnp.asarray(sig1 / math.sqrt(s["measurements"])), jnp.asarray(s[f"{pre}_{a_unit}"]) * a_si,
                  jnp.asarray(s["force_mN"]) * 1e-3, s["target_force_sigma_mN"] * 1e-3,
                  list(dict.fromkeys(layout[:k_pose])))


@dataclasses.dataclass(frozen=True)
class _Grid:
    """J and C over the two-actuator grid, at the configuration and at the
    allocation's configurations (one compiled map)."""

    t1: np.ndarray
    t2: np.ndarray
    ia: int
    ib: int
    points: np.ndarray  # (G, n) actuations
    bmap: object  # the grid's BoundMap
    J0: object
    C0: object
    Ja: object
    Ca: object
    failed: int  # grid points where the model solve failed


def _jacobian_map(st: _Study) -> _Grid:
    import jax.numpy as jnp

    from contforce import analysis as an

    s, pre, a_unit, a_si = st.s, st.pre, st.a_unit, st.a_si
    g = s["grid_points"]
    ia, ib = (i - 1 for i in s["grid_actuators"])
    t1 = np.linspace(*s[f"grid_{pre}1_{a_unit}"], g) * a_si
    t2 = np.linspace(*s[f"grid_{pre}2_{a_unit}"], g) * a_si
    pairs = np.asarray(an.workspace_grid(t1, t2))
    grid = np.tile(np.asarray(st.tau), (len(pairs), 1))
    grid[:, ia], grid[:, ib] = pairs[:, 0], pairs[:, 1]
    alloc_taus = jnp.asarray(s[f"allocation_{pre}_{a_unit}"]) * a_si
    everything = an.bound_map(st.robot, jnp.concatenate([jnp.asarray(grid), st.tau[None], alloc_taus]), st.F, st.sig)
    G = len(grid)
    bmap = an.BoundMap(*(a[:G] for a in everything))
    J0, C0 = everything.J[G], everything.C[G]
    Ja, Ca = everything.J[G + 1:], everything.C[G + 1:]
    if not (np.all(np.isfinite(np.asarray(J0))) and np.all(np.isfinite(np.asarray(C0)))):
        raise ConfigError(f"sensors.{pre}_{a_unit}: the model solve failed at the studied configuration")
    if not np.all(np.isfinite(np.asarray(Ca))):
        raise ConfigError(f"sensors.allocation_{pre}_{a_unit}: the model solve failed at one of its configurations")
    failed = int(np.sum(~np.isfinite(np.asarray(bmap.C)).all(axis=(1, 2))))
    return _Grid(t1, t2, ia, ib, grid, bmap, J0, C0, Ja, Ca, failed)


def _at_configuration(st: _Study, grid: _Grid, config):
    """Sensable directions, the bound's sensitivities, the required pose accuracy and
    (opt-in) the Monte Carlo RMSE's gradient at the configuration: `(directions,
    sensitivities, required, rows of sensitivities.csv, the Monte Carlo RMSE)`."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from contforce import analysis as an
    from contforce.simulation import monte_carlo_rmse

    from .. import build_filter, case_keys, fill_filter_defaults

    robot, m, s, N, target = st.robot, st.m, st.s, st.N, st.target

    @eqx.filter_jit
    def at_configuration(J, C, sig):
        halved = jax.vmap(lambda i: an.worst_force_sigma_from_jacobians(
            J, C, sig * jnp.where(jnp.arange(m) == i, 0.5, 1.0)))
        return (an.sensable_directions_from_jacobians(J, C, sig, an.position_rows(robot)),
                an.bound_sensitivities_from_jacobians(J, C, sig),
                an.required_pose_scale_from_jacobians(J, C, sig, target), halved(jnp.arange(m)))

    dirs, sens, req, halved = at_configuration(grid.J0, grid.C0, st.sig)
    mc_grad = [math.nan] * m
    mc_value = math.nan
    if s["mc_trials"] > 0:
        scenario = st.entry.scenarios[s["mc_scenario"]](robot)
        params = {k: v[1] for k, v in case_keys(config["robot"]).items()}
        params["filter"] = s["mc_filter"]
        fill_filter_defaults(params)
        f = lambda sg: monte_carlo_rmse(robot, scenario, lambda Q: build_filter(params, Q, robot), sg,  # noqa: E731
                                        num_trials=s["mc_trials"], num_average=N, final_steps=10)
        value, grad = eqx.filter_jit(lambda sg: (f(sg), jax.jacfwd(f)(sg)))(jnp.asarray(st.sig1))
        mc_value, mc_grad = float(value), np.asarray(grad)
    rows = []
    for i, (name, unit, k) in enumerate(st.display):
        rows.append([name, float(st.sig1[i] * k), unit, float(sens.gradient[i] / math.sqrt(N) / k * 1e3),
                     float(sens.elasticity[i]),
                     float(halved[i] * 1e3),
                     float(mc_grad[i] / k * 1e3),
                     float(mc_grad[i] * st.sig1[i] / mc_value) if s["mc_trials"] > 0 else math.nan])
    return dirs, sens, req, rows, mc_value


def _write_sensitivities(out, st: _Study, dirs, rows) -> None:
    """sensitivities.csv and directions.csv."""
    header = ["sensor", "sigma", "unit", "d_worst_force_sigma_mN_per_unit", "bound_elasticity",
              "worst_force_sigma_if_halved_mN", "d_mc_rmse_mN_per_unit", "mc_rmse_elasticity"]
    _csv(out / "sensitivities.csv", header, rows)
    load_names = list(st.robot.load_names)
    d = len(load_names)
    r = len(dirs.compliance_singular_values)
    _csv(out / "directions.csv", ["kind", "sigma_or_singular_value", "unit", *(f"direction_{n}" for n in load_names)],
         [[row, float(dirs.sigma[i] * 1e3), "mN", *np.asarray(dirs.directions[:, i]).tolist()]
          for i, row in enumerate(_bound_rows("bound", d))]
         + [[row, float(dirs.compliance_singular_values[i]), "m/N", *np.asarray(dirs.compliance_directions[:, i]).tolist()]
            for i, row in enumerate(_bound_rows("compliance", r))])


def _write_map(out, st: _Study, grid: _Grid):
    """bound_map.csv: the workspace map and the required pose accuracy there."""
    from contforce import analysis as an

    bmap, a_si, s = grid.bmap, st.a_si, st.s
    rmap = an.required_pose_scale_map(bmap, st.sig, st.target)
    scale = np.asarray(rmap.scale)
    act_names = st.robot.actuator_names
    load_names = list(st.robot.load_names)
    rows = [[float(grid.points[j, grid.ia] / a_si), float(grid.points[j, grid.ib] / a_si),
             float(bmap.worst_sigma[j] * 1e3), float(bmap.best_sigma[j] * 1e3),
             *np.asarray(bmap.worst_direction[j]).tolist(), float(scale[j]),
             *(float(scale[j] * s[key]) for key in st.pose_keys), int(rmap.feasible[j])]
            for j in range(len(grid.points))]
    _csv(out / "bound_map.csv", [f"{act_names[grid.ia]}_{st.a_unit}", f"{act_names[grid.ib]}_{st.a_unit}",
                                 "worst_force_sigma_mN", "best_force_sigma_mN",
                                 *(f"worst_direction_{n}" for n in load_names), "required_pose_scale",
                                 *(f"required_{key}" for key in st.pose_keys), "feasible"], rows)
    return rmap


def _write_allocation(out, st: _Study, grid: _Grid):
    """allocation.csv: the optimal split of the sensor budget."""
    from contforce import analysis as an

    s = st.s
    weights = np.ones(st.m) if s["cost_weights"] is None else np.asarray(s["cost_weights"])
    w_si = weights * np.asarray(st.sig) ** 2  # cost of sensor i = weights_i (σ_i,given / σ_i)²
    alloc = an.allocate_budget(grid.Ja, grid.Ca, st.sig, w_si)
    a_sig = np.asarray(alloc.sigmas) * math.sqrt(st.N)
    rows = [[name, float(st.sig1[i] * k), float(a_sig[i] * k), unit, float(alloc.share[i]),
             float(weights[i] / weights.sum())] for i, (name, unit, k) in enumerate(st.display)]
    _csv(out / "allocation.csv", ["sensor", "given_sigma", "optimal_sigma", "unit", "optimal_budget_share",
                                  "given_budget_share"], rows)
    return alloc, rows


NUISANCE_HEADER = ["parameter", "coordinate", "prior_sigma", "worst_force_sigma_mN", "rms_force_sigma_mN",
                   "cost_rms_mN", "d_rms_mN_per_prior_sigma", "rms_elasticity"]


def _write_nuisance(out, st: _Study, config):
    """nuisance.csv: the load's bound with the `[uncertainty]` parameters known, all
    unknown under their priors, and each alone unknown (`cf.calibration.force_crlb`
    at the configuration, the study's N measurements sharing the parameters), with the
    all-unknown RMS bound's gradient in each prior σ and its elasticity σ/RMS ∂RMS/∂σ
    (the largest: the prior to shrink first). Returns the `ParameterBound`."""
    import jax.numpy as jnp

    from contforce import calibration as cal
    from contforce.core import RESULTS

    robot = st.robot
    params = [parameter(v, robot) for v in config["uncertainty"]["parameters"]]
    b = cal.force_crlb(cal.Setup(robot), params, st.tau, st.F, jnp.diag(jnp.asarray(st.sig1) ** 2),
                       num_measurements=st.N)
    if b.result != RESULTS.successful:
        raise ConfigError(f"sensors.{st.pre}_{st.a_unit}: the bound with the [uncertainty] parameters failed there "
                          f"({b.result})")

    def sigmas(B):
        B = np.asarray(B)
        return math.sqrt(max(np.linalg.eigvalsh(B)[-1], 0.0)) * 1e3, math.sqrt(max(np.trace(B), 0.0)) * 1e3

    rms_all = sigmas(b.unknown)[1]
    rows = [["known", "", "", *sigmas(b.known), 0.0, "", ""],
            ["all unknown", "", "", *sigmas(b.unknown), rms_all - sigmas(b.known)[1], "", ""]]
    k = 0
    for i, p in enumerate(params):
        worst, rms = sigmas(b.each[i])
        for name, sigma in zip(p.names(robot), np.asarray(p.prior_sigma(robot))):
            g = float(b.sigma_gradient[k]) * 1e3
            rows.append([b.names[i], name, float(sigma), worst, rms, float(b.cost[i]) * 1e3, g, g * sigma / rms_all])
            k += 1
    _csv(out / "nuisance.csv", NUISANCE_HEADER, rows)
    return b, rows


def _summary(echo, st: _Study, dirs, sens, req, rmap, alloc, failed_grid: int, nuisance=None) -> None:
    import optimistix as optx

    s, pre, a_unit = st.s, st.pre, st.a_unit
    echo(f"contforce sensors: robot at {pre} = {s[f'{pre}_{a_unit}']} {a_unit}, F = {s['force_mN']} mN, "
         f"{st.N} measurement(s) averaged")
    worst_dir = ", ".join(f"{v:+.3f}" for v in np.asarray(dirs.directions[:, -1]))
    echo(f"  worst-direction force sigma (CRLB): {sens.worst_sigma * 1e3:.2f} mN along "
         f"[{worst_dir}]; best {dirs.sigma[0] * 1e3:.2f} mN")
    best = int(np.argmax(np.asarray(sens.elasticity)))
    echo(f"  improving {st.display[best][0]} buys most: elasticity {float(sens.elasticity[best]):.2f} "
         "(% change of the worst force sigma per % change of that sensor's sigma)")
    if bool(req.feasible):
        limits = " and ".join(f"{key.split('_sigma')[0]} sigma <= {float(req.scale) * s[key]:.4g} {_unit(key)[0]}"
                              for key in st.pose_keys)
        echo(f"  to resolve {s['target_force_sigma_mN']} mN in every direction here: {limits} "
             f"(scale {float(req.scale):.4g})")
    else:
        echo(f"  {s['target_force_sigma_mN']} mN cannot be resolved here by any pose sensor: the actuator "
             f"noise alone limits the worst force sigma to {float(req.limit) * 1e3:.2f} mN")
    feas = np.asarray(rmap.feasible)
    echo(f"  workspace map: target reachable at {feas.mean():.0%} of {len(feas)} grid points"
         + (f" ({failed_grid} where the model solve failed)" if failed_grid else ""))
    echo(f"  optimal budget split: mean worst force sigma {float(alloc.objective) * 1e3:.2f} mN "
         f"against {float(alloc.baseline) * 1e3:.2f} mN for the given sensors, same cost "
         f"({'converged' if alloc.result == optx.RESULTS.successful else 'NOT converged'}, "
         f"{int(alloc.num_steps)} BFGS steps)")
    if nuisance is not None:
        _, rows = nuisance
        known, everything, each = rows[0], rows[1], rows[2:]
        costly = max(each, key=lambda r: r[5])
        first = max(each, key=lambda r: r[7])
        echo(f"  with the [uncertainty] parameters unknown: worst force sigma {everything[3]:.2f} mN (known: "
             f"{known[3]:.2f} mN); costliest alone: {costly[0]} (+{costly[5]:.2f} mN RMS); shrink first: the prior "
             f"of {first[1]} (elasticity {first[7]:.2f})")


def _display_unit(key: str) -> tuple[str, float]:
    """A sensor key's display unit and the factor from SI to it."""
    unit, si = _unit(key)
    return unit, 1.0 / si


# --- the command ---

PARSER = dict(help="sensor-accuracy study: sensitivities, required accuracy, budget allocation",
        description="How accurate must the sensors be? Gradients of the Cramér–Rao bound and of a "
        "filter's Monte Carlo RMSE with respect to every sensor, the required pose accuracy over the "
        "workspace, and the optimal split of a sensor budget (default: the paper's robot and Q).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", default=None, metavar="CONFIG.toml",
                     help="[robot] and [sensors] tables (default: the paper's robot and Q)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")


def run(args: argparse.Namespace) -> int:
    from .. import read_text

    config = parse_sensor_config(read_text(args.config), source=args.config or "")
    run_sensor_study(config, args.out)
    print(f"contforce: wrote {args.out}/ (sensitivities.csv, bound_map.csv, allocation.csv, directions.csv"
          f"{', nuisance.csv' if 'uncertainty' in config else ''} and plots)")
    return 0
