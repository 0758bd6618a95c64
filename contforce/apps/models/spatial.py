"""`[robot] model = "spatial"`: how the commands build and measure the spatial robot
its keys, sensors and scenarios."""

from __future__ import annotations

import math

import numpy as np

from .._config import ConfigError, Tables, check_type, reject_unknown
from .._registry import ModelEntry, signature_defaults
from .planar import STABILITY_MEANING

MN = 1e-3

_TENDON_KEYS = {
    "straight": {"offset": "body-frame [x, y] (m), or a radial offset (m) with angle_deg",
                 "angle_deg": "angle from the body x axis (deg), with a scalar offset",
                 "end": "arc length where it ends (m); default the tip"},
    "helical": {"offset": "radial offset (m)", "phase_deg": "phase (deg)", "rate": "twist rate (rad/m)",
                "end": "arc length where it ends (m); default the tip"},
}


def _tendon(spec, where):
    from contforce.spatial import Tendon

    if not isinstance(spec, dict):
        raise ConfigError(f"{where} must be a table such as {{ kind = \"straight\", offset = [0.008, 0.0] }}")
    spec = dict(spec)
    kind = spec.pop("kind", "straight")
    if kind not in _TENDON_KEYS:
        raise ConfigError(f"{where}.kind must be one of {', '.join(_TENDON_KEYS)}, got {kind!r}")
    reject_unknown(where, spec, set(_TENDON_KEYS[kind]))
    end = spec.get("end")
    if end is not None:
        end = check_type(f"{where}.end", end, float)
    if kind == "straight":
        offset = spec.get("offset", [0.008, 0.0])
        angle = spec.get("angle_deg")
        if angle is not None:
            return Tendon.straight(check_type(f"{where}.offset", offset, float),
                                   angle=math.radians(check_type(f"{where}.angle_deg", angle, float)), end=end)
        return Tendon.straight(check_type(f"{where}.offset", offset, list), end=end)
    return Tendon.helical(check_type(f"{where}.offset", spec.get("offset", 0.008), float),
                          math.radians(check_type(f"{where}.phase_deg", spec.get("phase_deg", 0.0), float)),
                          check_type(f"{where}.rate", spec.get("rate", 10.0), float), end=end)


_DISTRIBUTED_KEYS = {
    "load_centres": (list, "load = \"distributed\": the centres of its Gaussian basis (m), e.g. [0.06, 0.12, 0.18, 0.242]"),
    "load_width": (float, "load = \"distributed\": the Gaussians' width σ (m); default the centres' smallest spacing"),
    "load_correlation_length": (float, "load = \"distributed\": the coefficients' prior correlation length along the "
                                "backbone (m; the smoothness of the profile); default load_width"),
}


def _build(values):
    from contforce.numerics import ConjugatePointTest
    from contforce.spatial import SpatialSolver, SpatialTendonRobot

    kwargs = dict(values)
    if kwargs.pop("check_stability", False):
        kwargs["solver"] = SpatialSolver(stability=ConjugatePointTest())
    basis = {k: kwargs.pop(k) for k in _DISTRIBUTED_KEYS if k in kwargs}
    if kwargs.get("load") == "distributed":
        from contforce.spatial import DistributedForce

        if "load_centres" not in basis:
            raise ConfigError("robot.load = \"distributed\" needs robot.load_centres: the basis' centres (m)")
        if kwargs.get("load_at") is not None or kwargs.get("load_direction") is not None:
            raise ConfigError("robot.load = \"distributed\" takes load_centres, load_width and "
                              "load_correlation_length, not load_at or load_direction")
        kwargs["load"] = DistributedForce([check_type("robot.load_centres[]", c, float) for c in basis["load_centres"]],
                                          basis.get("load_width"), basis.get("load_correlation_length"))
    elif basis:
        raise ConfigError(f"robot.{next(iter(basis))} applies only to load = \"distributed\"")
    if "tendons" in kwargs:
        specs = kwargs["tendons"]
        if not specs:
            raise ConfigError("robot.tendons must list at least one tendon")
        kwargs["tendons"] = [_tendon(t, f"robot.tendons[{i}]") for i, t in enumerate(specs)]
    return SpatialTendonRobot(**kwargs)


def _sigmas(v, model):
    """σ per tangent component of the measurement (SI): the tip-pose sensor's
    [p; φ; tensions], or the shape sensor's [p_1 … p_K; (φ); tensions]."""
    if model.sensor.name == "tip-pose":
        points = [v["position_sigma_mm"] * 1e-3] * 3
    else:
        points = [v["shape_sigma_mm"] * 1e-3] * (3 * len(model.sensor_at))
    angles = [math.radians(v["orientation_sigma_deg"])] * 3 if model.sensor_orientation else []
    return np.array(points + angles + [v["tension_sigma_N"]] * model.num_actuators)


def _draw_bound(robot, tau, F, B, scale, label):
    """`contforce sensors`' directions picture: the backbone in 3-D and the force
    bound B (N²) as an ellipsoid at the load (for a force of known direction, ±σ
    along it), `scale` mm per mN."""
    import jax.numpy as jnp

    from contforce import plot as cfp

    fig, ax = cfp.figure_3d()
    force, moment, points = robot.loads_of(jnp.asarray(F, dtype=float))
    if points:  # the point force's arc length (of candidates, the indexed one)
        at = points[int(robot.load_index)][0] if isinstance(robot.load_at, tuple) else points[0][0]
    else:
        at = float(robot.length)
    cfp.plot_spatial_robot(ax, robot, tau, force, moment, point_forces=points, discs=(at,), label="backbone")
    samples = cfp.spatial_samples(robot, discs=(at,))  # the drawing's solve, compiled once
    pts, _ = robot.backbone(tau, force, moment, point_forces=points, at=samples)
    p = pts[samples.index(float(at))]
    B = np.asarray(B)
    if B.shape == (3, 3):
        cfp.plot_force_ellipsoid(ax, B, np.asarray(p), k=1.0, force_scale=scale, label=label)
    else:
        u = np.asarray(robot.load_direction) * np.sqrt(B[0, 0])
        for sign in (1, -1):
            cfp.plot_force_arrow_3d(ax, p, sign * u, force_scale=scale, color=cfp.FORCE_COLOR,
                                    label=label if sign > 0 else None)
    ax.legend(loc="upper left", fontsize=7)
    return fig, ax


def _scenarios():
    from contforce.spatial import disc_load, distributed_load, spatial_test1, spatial_test2

    return {"spatial-test1": lambda model: spatial_test1(),
            "spatial-test2": lambda model: spatial_test2(model),
            "disc-load": lambda model: disc_load(model),
            "distributed-load": lambda model: distributed_load(model)}


def _log_limits(robot) -> dict:
    """What a log of the spatial robot can plausibly hold (SI): backbone points within
    1.5 robot lengths of the base, and tensions that would bend the unloaded rod
    through at most two full turns (4π EI / (r L), r the largest tendon offset at the
    base)."""
    L = float(robot.length)
    EI = float(np.min(np.diag(np.asarray(robot.K_bt))[:2]))
    r = max(float(np.linalg.norm(np.asarray(t.routing(0.0)[0])[:2])) for t in robot.tendons)
    limits = {name: (1.5 * L, "a log in mm? positions are in m") for name in robot.output_space.coordinate_names
              if name[:1] in "xyz" and name[1:].isdigit() or name in ("x", "y", "z")}
    if r > 0:
        limits.update({name: (4 * math.pi * EI / (r * L), "a log in mN? tensions are in N")
                       for name in robot.actuator_names})
    return limits


def spatial_entry() -> ModelEntry:
    from contforce.spatial import SpatialTendonRobot

    keys = signature_defaults(SpatialTendonRobot, {
        "length": (float, "backbone length (m)"),
        "radius": (float, "a solid rod's radius (m); default 0.4 mm"),
        "outer_radius": (float, "a tube's outer radius (m), with inner_radius"),
        "inner_radius": (float, "a tube's inner radius (m)"),
        "youngs_modulus": (float, "Young's modulus (Pa)"),
        "shear_modulus": (float, "shear modulus (Pa); default from poisson_ratio"),
        "poisson_ratio": (float, "Poisson's ratio; default 0.3"),
        "kirchhoff": (bool, "inextensible and unshearable (true) or the full Cosserat rod (false)"),
        "density": (float, "the rod's density (kg/m³), for its weight"),
        "gravity": (list, "gravity (m/s², world [x, y, z])"),
        "distributed_force": (list, "a further uniform load (N/m, world)"),
        "precurvature": (list, "the backbone's residual curvature and twist where unloaded (1/m, body frame "
                         "[u_x, u_y, u_z]); default straight"),
        "discs": (list, "the spacer discs' arc lengths (m), where tendons lose tension to friction and the discs' "
                  "weight acts; default none"),
        "disc_friction": (float, "friction at each disc: a tendon keeps e^(-disc_friction) of its tension past it "
                          "(0.04 ≈ 4 % lost per disc)"),
        "disc_mass": (float, "each disc's mass (kg), its weight under gravity"),
        "kink_forces": (bool, "the push of continuing tendons where another ends"),
        "load": (str, "what the filters estimate: force (tip, 3), wrench (tip, 6), point (at load_at, 3) or "
                 "distributed (a force density on a Gaussian basis, 3 per centre, N/m: the prior_force_sigma_mN "
                 "keys are then mN/m)"),
        "load_at": (float, "arc length of the point force when load = \"point\" (m)"),
        "load_direction": (list, "a known world direction of the force: the filters estimate its magnitude"),
        "sensor": (str, "tip-pose (the tip position and orientation) or shape (backbone positions)"),
        "sensor_at": (list, "shape sensor: arc lengths of the measured points (m); default ten discs L/10 ... L"),
        "sensor_orientation": (bool, "also measure the tip orientation (default: tip-pose yes, shape no)"),
    })
    keys["check_stability"] = (bool, False, STABILITY_MEANING)
    keys.update({name: (kind, None, meaning) for name, (kind, meaning) in _DISTRIBUTED_KEYS.items()})
    keys["tendons"] = (Tables, None, ("tendon tables, e.g. [{ kind = \"straight\", offset = [0.008, 0.0], end = 0.242 }, "
                                    "{ kind = \"helical\", offset = 0.008, phase_deg = 0, rate = 10 }]; default four "
                                    "straight tendons at 8 mm, 0/90/180/270 deg"))
    return ModelEntry(
        name="spatial", build=_build, keys=keys,
        sensor_keys={
            "position_sigma_mm": (float, 1.0, "tip-position sensor σ per axis (mm)"),
            "shape_sigma_mm": (float, 0.5, "shape sensor: σ per axis of each backbone point (mm)"),
            "orientation_sigma_deg": (float, 1.0, "tip-orientation sensor σ per axis (deg, world rotation vector)"),
            "tension_sigma_N": (float, 0.125, "tension sensor σ per tendon (N)"),
        },
        sensor_sigmas=_sigmas,
        process_key=("process_tension_sigma_mN", MN, 30.0,
                     "recursive/iterated/unscented: tension random-walk σ per step (mN)"),
        scenarios=_scenarios(),
        # spatial-test2's tensions; the workspace of tendons 1 and 2 (3 and 4 held);
        # four configurations along spatial-test1; the Monte Carlo RMSE gradient is
        # opt-in (forward mode through 100 filter steps of the rod: minutes per 8 trials)
        study=dict(actuation=("tension", "N", 1.0), configuration=[1.5, 0.5, 0.2, 0.5],
                   grid=([0.0, 2.5], [0.0, 2.5]), grid_points=21,
                   allocation=[[1.5, 0.5, 0.0, 0.5], [1.0, 0.5, 0.5, 0.5], [0.5, 0.5, 1.0, 0.5], [0.0, 0.5, 1.5, 0.5]],
                   mc_scenario="spatial-test2", mc_trials=0, draw=_draw_bound),
        log_limits=_log_limits,
    )
