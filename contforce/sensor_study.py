"""`contforce sensors`: a sensor-accuracy study from a TOML config.

    [robot]   as for `contforce sweep`
    [sensors] the keys of `SENSOR_KEYS` below (every one documented in the README)

Writes to DIR: `sensitivities.csv` (which sensor improvement buys most: the bound's
gradient and elasticity for every sensor, and a filter's Monte Carlo RMSE gradient
through the filter and the solver), `bound_map.csv` (worst/best-direction force σ,
the least observable direction and the required pose accuracy over a τ grid),
`allocation.csv` (the optimal split of the sensor budget), `directions.csv`, the
resolved `config.json` and plots of each.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from .apps import (
    FILTERS, ConfigError, atomic_write, build_model, check_out_dir, check_type, model_entry, parse_robot,
    parse_toml, reject_unknown, table)

SENSOR_KEYS = {
    "tau_mNm": (list, [12.0, 6.0], "the configuration studied: tendon moments (mN m)"),
    "force_mN": (list, [0.0, 0.0], "the tip force there (mN)"),
    "position_sigma_mm": (float, 1.0, "tip-position sensor σ per axis (mm)"),
    "angle_sigma_deg": (float, 1.0, "tip-angle sensor σ (deg)"),
    "tau_sigma_mNm": (float, 1.0, "actuator-moment sensor σ per tendon (mN m)"),
    "measurements": (int, 100, "independent measurements at a configuration (the paper's better sensor: 100)"),
    "target_force_sigma_mN": (float, 5.0, "force σ to resolve in every direction (mN)"),
    "grid_tau1_mNm": (list, [-15.0, 15.0], "τ1 range of the workspace map (mN m)"),
    "grid_tau2_mNm": (list, [-15.0, 15.0], "τ2 range of the workspace map (mN m)"),
    "grid_points": (int, 31, "grid points per axis"),
    "cost_weights": (list, None, "cost of each sensor at the given σ (default 1 each); cost ∝ w/σ²"),
    "allocation_tau_mNm": (list, [[12.0, 6.0], [6.0, 3.0], [-6.0, -3.0], [-12.0, -6.0]],
                           "configurations whose mean worst force σ the allocation minimises (mN m)"),
    "mc_filter": (str, "paper", "filter for the Monte Carlo RMSE sensitivity"),
    "mc_scenario": (str, "test2", "scenario for it: 'test1' or 'test2'"),
    "mc_trials": (int, 32, "trials for it (0 skips it)"),
}


def parse_sensor_config(text: str | None, source: str = "config") -> dict:
    raw = parse_toml(text, source)
    reject_unknown("", raw, {"robot", "sensors"})
    robot = parse_robot(table("robot", raw.get("robot", {})))
    if robot.get("model", "planar") != "planar":
        raise ConfigError("robot.model: contforce sensors studies the planar robot (its workspace map is "
                          f"over (τ1, τ2)), got {robot['model']!r}")
    model = build_model(robot)
    n, d, m = model.num_actuators, model.load_dim, model.measurement_space.dim
    sens = table("sensors", raw.get("sensors", {}))
    reject_unknown("sensors", sens, SENSOR_KEYS)
    cfg = {}
    for key, (kind, default, _) in SENSOR_KEYS.items():
        value = sens.get(key, default)
        where = f"sensors.{key}"
        if value is None:
            cfg[key] = None
            continue
        if key == "allocation_tau_mNm":
            if not (isinstance(value, list) and value and all(isinstance(r, list) for r in value)):
                raise ConfigError(f"{where} must be a list of τ vectors, got {value!r}")
            cfg[key] = [check_type(f"{where}[{i}]", r, list) for i, r in enumerate(value)]
            if any(len(r) != n for r in cfg[key]):
                raise ConfigError(f"{where}: every τ needs {n} values")
            continue
        value = check_type(where, value, kind)
        if kind in (int, float) and key != "mc_trials" and value <= 0:
            raise ConfigError(f"{where} must be positive, got {value!r}")
        if key == "mc_trials" and value < 0:
            raise ConfigError(f"{where} must be non-negative, got {value!r}")
        cfg[key] = value
    lengths = {"tau_mNm": n, "force_mN": d, "grid_tau1_mNm": 2, "grid_tau2_mNm": 2, "cost_weights": m}
    for key, size in lengths.items():
        if cfg[key] is not None and len(cfg[key]) != size:
            raise ConfigError(f"sensors.{key} must have {size} values, got {len(cfg[key])}")
    if cfg["cost_weights"] is not None and min(cfg["cost_weights"]) <= 0:
        raise ConfigError("sensors.cost_weights must be positive")
    if n != 2:
        raise ConfigError("contforce sensors maps the workspace over (τ1, τ2): the robot needs 2 tendons")
    for key in ("grid_tau1_mNm", "grid_tau2_mNm"):
        if cfg[key][1] <= cfg[key][0]:
            raise ConfigError(f"sensors.{key} must be [low, high] with low < high")
    if cfg["grid_points"] < 2:
        raise ConfigError("sensors.grid_points must be at least 2")
    if cfg["mc_filter"] not in FILTERS:
        raise ConfigError(f"sensors.mc_filter must be one of {', '.join(FILTERS)}, got {cfg['mc_filter']!r}")
    presets = model_entry("planar").scenarios
    if cfg["mc_scenario"] not in presets:
        raise ConfigError(f"sensors.mc_scenario must be one of {', '.join(presets)}")
    return {"robot": robot, "sensors": cfg}


def _csv(path: Path, header, rows) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in r])
    atomic_write(path, buf.getvalue())


DISPLAY = [("x", "mm", 1e3), ("y", "mm", 1e3), ("theta", "deg", 180 / math.pi),
           ("tau1", "mNm", 1e3), ("tau2", "mNm", 1e3)]


def run_sensor_study(config: dict, out: str | Path, echo=print) -> dict:
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import optimistix as optx

    from . import analysis as an
    from .apps import build_filter, case_keys, fill_filter_defaults
    from .simulation import monte_carlo_rmse

    out = check_out_dir(out)
    s = config["sensors"]
    robot = build_model(config["robot"])
    N = s["measurements"]
    sig1 = np.array([s["position_sigma_mm"] * 1e-3] * 2 + [math.radians(s["angle_sigma_deg"])]
                    + [s["tau_sigma_mNm"] * 1e-3] * 2)
    sig = jnp.asarray(sig1 / math.sqrt(N))  # the σ's of the N-measurement mean
    tau = jnp.asarray(s["tau_mNm"]) * 1e-3
    F = jnp.asarray(s["force_mN"]) * 1e-3
    target = s["target_force_sigma_mN"] * 1e-3
    results = {}

    # one compiled map of J and C: the grid, the studied configuration, the allocation's
    g = s["grid_points"]
    t1 = np.linspace(*s["grid_tau1_mNm"], g) * 1e-3
    t2 = np.linspace(*s["grid_tau2_mNm"], g) * 1e-3
    grid = an.workspace_grid(t1, t2)
    alloc_taus = jnp.asarray(s["allocation_tau_mNm"]) * 1e-3
    everything = an.bound_map(robot, jnp.concatenate([grid, tau[None], alloc_taus]), F, sig)
    G = len(grid)
    bmap = an.BoundMap(*(a[:G] for a in everything))
    J0, C0 = everything.J[G], everything.C[G]
    Ja, Ca = everything.J[G + 1:], everything.C[G + 1:]

    # 1. sensable directions and sensitivities at the configuration
    @eqx.filter_jit
    def at_configuration(J, C, sig):
        halved = jax.vmap(lambda i: an.worst_force_sigma_from_jacobians(
            J, C, sig * jnp.where(jnp.arange(5) == i, 0.5, 1.0)))
        return (an.sensable_directions_from_jacobians(J, C, sig), an.bound_sensitivities_from_jacobians(J, C, sig),
                an.required_pose_scale_from_jacobians(J, C, sig, target), halved(jnp.arange(5)))

    dirs, sens, req, halved = at_configuration(J0, C0, sig)
    mc_grad = [math.nan] * 5
    mc_value = math.nan
    if s["mc_trials"] > 0:
        scenario = model_entry("planar").scenarios[s["mc_scenario"]](robot)
        params = {k: v[1] for k, v in case_keys(config["robot"]).items()}
        params["filter"] = s["mc_filter"]
        fill_filter_defaults(params)
        f = lambda sg: monte_carlo_rmse(robot, scenario, lambda Q: build_filter(params, Q, robot), sg,
                                        num_trials=s["mc_trials"], num_average=N, final_steps=10)
        value, grad = eqx.filter_jit(lambda sg: (f(sg), jax.jacfwd(f)(sg)))(jnp.asarray(sig1))
        mc_value, mc_grad = float(value), np.asarray(grad)
    rows = []
    for i, (name, unit, k) in enumerate(DISPLAY):
        rows.append([name, float(sig1[i] * k), unit, float(sens.gradient[i] / math.sqrt(N) / k * 1e3),
                     float(sens.elasticity[i]),
                     float(halved[i] * 1e3),
                     float(mc_grad[i] / k * 1e3),
                     float(mc_grad[i] * sig1[i] / mc_value) if s["mc_trials"] > 0 else math.nan])
    _csv_header = ["sensor", "sigma", "unit", "d_worst_force_sigma_mN_per_unit", "bound_elasticity",
                   "worst_force_sigma_if_halved_mN", "d_mc_rmse_mN_per_unit", "mc_rmse_elasticity"]
    out.mkdir(parents=True, exist_ok=True)
    _csv(out / "sensitivities.csv", _csv_header, rows)
    _csv(out / "directions.csv", ["kind", "sigma_or_singular_value", "unit", "direction_Fx", "direction_Fy"], [
        ["bound_best", float(dirs.sigma[0] * 1e3), "mN", *np.asarray(dirs.directions[:, 0]).tolist()],
        ["bound_worst", float(dirs.sigma[1] * 1e3), "mN", *np.asarray(dirs.directions[:, 1]).tolist()],
        ["compliance_max", float(dirs.compliance_singular_values[0]), "m/N",
         *np.asarray(dirs.compliance_directions[:, 0]).tolist()],
        ["compliance_min", float(dirs.compliance_singular_values[1]), "m/N",
         *np.asarray(dirs.compliance_directions[:, 1]).tolist()],
    ])
    results.update(worst=float(sens.worst_sigma), sensitivities=rows, required=req, mc_value=mc_value)

    # 2. the workspace map and the required pose accuracy there
    rmap = an.required_pose_scale_map(bmap, sig, target)
    scale = np.asarray(rmap.scale)
    map_rows = []
    for j in range(len(grid)):
        map_rows.append([float(grid[j, 0] * 1e3), float(grid[j, 1] * 1e3), float(bmap.worst_sigma[j] * 1e3),
                         float(bmap.best_sigma[j] * 1e3), float(bmap.worst_direction[j, 0]),
                         float(bmap.worst_direction[j, 1]), float(scale[j]),
                         float(scale[j] * sig1[0] * 1e3), float(scale[j] * math.degrees(sig1[2])),
                         int(rmap.feasible[j])])
    _csv(out / "bound_map.csv", ["tau1_mNm", "tau2_mNm", "worst_force_sigma_mN", "best_force_sigma_mN",
                                 "worst_direction_Fx", "worst_direction_Fy", "required_pose_scale",
                                 "required_position_sigma_mm", "required_angle_sigma_deg", "feasible"], map_rows)

    # 3. the optimal allocation of the sensor budget
    weights = np.ones(5) if s["cost_weights"] is None else np.asarray(s["cost_weights"])
    w_si = weights * np.asarray(sig) ** 2  # cost of sensor i = weights_i (σ_i,given / σ_i)²
    alloc = an.allocate_budget(Ja, Ca, sig, w_si)
    a_sig = np.asarray(alloc.sigmas) * math.sqrt(N)
    alloc_rows = [[name, float(sig1[i] * k), float(a_sig[i] * k), unit, float(alloc.share[i]),
                   float(weights[i] / weights.sum())] for i, (name, unit, k) in enumerate(DISPLAY)]
    _csv(out / "allocation.csv", ["sensor", "given_sigma", "optimal_sigma", "unit", "optimal_budget_share",
                                  "given_budget_share"], alloc_rows)
    results.update(allocation=alloc, map=bmap, rmap=rmap, grid=(t1, t2))

    atomic_write(out / "config.json", json.dumps(config, indent=2) + "\n")
    _plots(out, robot, tau, F, sig, dirs, rows, (t1, t2), bmap, rmap, sig1, alloc_rows, alloc, s)

    echo(f"contforce sensors: robot at tau = {s['tau_mNm']} mN m, F = {s['force_mN']} mN, "
         f"{N} measurement(s) averaged")
    echo(f"  worst-direction force sigma (CRLB): {sens.worst_sigma * 1e3:.2f} mN along "
         f"[{dirs.directions[0, 1]:+.3f}, {dirs.directions[1, 1]:+.3f}]; best {dirs.sigma[0] * 1e3:.2f} mN")
    best = int(np.argmax(np.asarray(sens.elasticity)))
    echo(f"  improving {DISPLAY[best][0]} buys most: elasticity {float(sens.elasticity[best]):.2f} "
         "(% change of the worst force sigma per % change of that sensor's sigma)")
    if bool(req.feasible):
        echo(f"  to resolve {s['target_force_sigma_mN']} mN in every direction here: position sigma <= "
             f"{float(req.scale) * s['position_sigma_mm']:.4g} mm and angle sigma <= "
             f"{float(req.scale) * s['angle_sigma_deg']:.4g} deg (scale {float(req.scale):.4g})")
    else:
        echo(f"  {s['target_force_sigma_mN']} mN cannot be resolved here by any pose sensor: the actuator "
             f"noise alone limits the worst force sigma to {float(req.limit) * 1e3:.2f} mN")
    feas = np.asarray(rmap.feasible)
    echo(f"  workspace map: target reachable at {feas.mean():.0%} of {len(feas)} grid points")
    echo(f"  optimal budget split: mean worst force sigma {float(alloc.objective) * 1e3:.2f} mN "
         f"against {float(alloc.baseline) * 1e3:.2f} mN for the given sensors, same cost "
         f"({'converged' if alloc.result == optx.RESULTS.successful else 'NOT converged'}, "
         f"{int(alloc.num_steps)} BFGS steps)")
    return results


def _plots(out, robot, tau, F, sig, dirs, rows, grid, bmap, rmap, sig1, alloc_rows, alloc, s):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from . import plot as cfp

    t1, t2 = grid
    g = len(t1)
    ext = [t1[0] * 1e3, t1[-1] * 1e3, t2[0] * 1e3, t2[-1] * 1e3]
    with plt.rc_context(cfp.STYLE):
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 4.2), layout="constrained")
        worst = np.asarray(bmap.worst_sigma).reshape(g, g) * 1e3
        finite = np.where(np.isfinite(worst), worst, np.nan)
        im = a1.imshow(finite, origin="lower", extent=ext, aspect="auto",
                       norm=LogNorm(vmin=np.nanmin(finite), vmax=np.nanmax(finite)), cmap="viridis")
        fig.colorbar(im, ax=a1, label="worst-direction force σ (mN)")
        a1.contour(t1 * 1e3, t2 * 1e3, finite, levels=[s["target_force_sigma_mN"]], colors="w", linewidths=1.2)
        a1.plot(*(np.asarray(tau) * 1e3), "r*", ms=10, label="studied configuration")
        a1.set_xlabel("τ1 (mN m)")
        a1.set_ylabel("τ2 (mN m)")
        a1.set_title(f"Cramér–Rao bound over the workspace (white: {s['target_force_sigma_mN']} mN)")
        a1.legend(loc="upper left")
        scale = np.asarray(rmap.scale).reshape(g, g) * s["position_sigma_mm"]
        feas = np.asarray(rmap.feasible).reshape(g, g)
        shown = np.where(feas & np.isfinite(scale) & (scale > 0), scale, np.nan)
        im2 = a2.imshow(shown, origin="lower", extent=ext, aspect="auto", norm=LogNorm(), cmap="magma")
        fig.colorbar(im2, ax=a2, label="required position σ (mm), angle σ scaled alike")
        a2.set_xlabel("τ1 (mN m)")
        a2.set_ylabel("τ2 (mN m)")
        a2.set_title(f"pose accuracy needed to resolve {s['target_force_sigma_mN']} mN (blank: impossible)")
        fig.savefig(out / "bound_map.png")
        plt.close(fig)

        fig, (b1, b2) = plt.subplots(1, 2, figsize=(10.5, 3.8), layout="constrained")
        names = [r[0] for r in rows]
        x = np.arange(len(names))
        b1.bar(x - 0.2, [r[4] for r in rows], 0.4, label="Cramér–Rao bound (worst direction)")
        if s["mc_trials"] > 0:
            b1.bar(x + 0.2, [r[7] for r in rows], 0.4, label=f"Monte Carlo RMSE, {s['mc_filter']} filter")
        b1.set_xticks(x, names)
        b1.set_ylabel("elasticity d log σ_F / d log σ_i")
        b1.set_title("which sensor improvement buys most")
        b1.legend()
        b2.bar(x - 0.2, [r[1] / r[1] for r in alloc_rows], 0.4, label="given", color="0.6")
        b2.bar(x + 0.2, [r[2] / r[1] for r in alloc_rows], 0.4, label="optimal (same budget)", color="tab:green")
        b2.set_yscale("log")
        b2.set_xticks(x, names)
        b2.set_ylabel("σ relative to the given sensor")
        b2.set_title(f"budget allocation: mean worst σ {float(alloc.baseline) * 1e3:.1f} → "
                     f"{float(alloc.objective) * 1e3:.1f} mN")
        b2.legend()
        fig.savefig(out / "sensitivities.png")
        plt.close(fig)

        fig, ax = plt.subplots(figsize=(5.5, 5), layout="constrained")
        cfp.plot_robot(ax, robot, tau, F, label="backbone")
        p = cfp.backbone(robot, tau, F)[-1]
        B = np.asarray(dirs.directions) @ np.diag(np.asarray(dirs.sigma) ** 2) @ np.asarray(dirs.directions).T
        k = 20.0 / max(float(dirs.sigma[1]) * 1e3, 1e-12)  # draw the worst σ as 20 mm
        cfp.plot_ellipse(ax, B * k**2, center=p, color=cfp.FORCE_COLOR,
                         label=f"force bound 1σ ellipse (worst {float(dirs.sigma[1]) * 1e3:.1f} mN = 20 mm)")
        ax.set_title("sensable (short axis) and insensable (long axis) force directions")
        ax.legend(loc="lower left")
        fig.savefig(out / "directions.png")
        plt.close(fig)
