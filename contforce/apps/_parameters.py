"""Uncertain parameters in a config: the `[[calibration.parameters]]` tables of
`contforce calibrate` and the `[[uncertainty.parameters]]` tables of `contforce
sweep` and `estimate`, one table per `cf.calibration` parameter, validated whole."""

from __future__ import annotations

import math

import numpy as np

from ._config import ConfigError, check_type, reject_unknown

#: `kind` of a parameter table: its keys, `{key: (type, default, meaning)}` (default
#: None: required).
PARAMETER_KEYS = {
    "stiffness_scale": {"sigma": (float, None, "prior σ of log(scale): relative (0.5 ≈ ±50 %)"),
                        "part": (str, "bending", "bending (EI, Young's modulus) or torsion (GJ, shear modulus)"),
                        "mean": (float, 1.0, "prior mean of the scale")},
    "tension_scale": {"sigma": (float, None, "prior σ of log(scale): tension along the tendon = scale × measured"),
                      "tendon": (int, None, "the tendon (1-based); default one scale for every tendon"),
                      "mean": (float, 1.0, "prior mean of the scale")},
    "tendon_angle": {"tendon": (int, None, "the tendon (1-based)"),
                     "sigma_deg": (float, None, "prior σ of its angular position's error (deg)"),
                     "mean_deg": (float, 0.0, "prior mean of the error (deg)")},
    "tendon_offset": {"tendon": (int, None, "the tendon (1-based)"),
                      "sigma": (float, None, "prior σ of log(scale) of its distance from the backbone"),
                      "mean": (float, 1.0, "prior mean of the scale")},
    "sensor_frame": {"rotation_sigma_deg": (float, 180.0, "prior σ of the frame's rotation per axis (deg)"),
                     "translation_sigma_mm": (float, 1000.0, "prior σ of the frame's translation per axis (mm)")},
    "friction_loss": {"sigma": (float, None, "prior σ of the friction at each disc (the robot's disc_friction μ: "
                                         "e^(-μ) of the tension kept per disc)"),
                      "mean": (float, 0.0, "prior mean of μ (one value for every tendon)")},
    "precurvature": {"sigma": (float, None, "prior σ of the residual curvature's two bending components (1/m)"),
                     "twist_sigma": (float, None, "prior σ of its twist (1/m); default: the twist not estimated")},
    "load_transmission": {"sigma": (float, None, "prior σ of log(share): the share of the log's known loads that "
                                                 "reaches the robot (a weight over a pulley)"),
                          "mean": (float, 1.0, "prior mean of the share")},
    "gravity_direction": {"sigma_deg": (float, None, "prior σ of gravity's tilt across its nominal direction (deg, "
                                                     "per axis)")},
    "field_scale": {"field": (str, None, "a positive array field of the robot (e.g. density)"),
                    "sigma": (float, None, "prior σ of log(scale)"), "mean": (float, 1.0, "prior mean of the scale")},
}

#: In `[[uncertainty.parameters]]`: the parameter's value in the simulated truth (a
#: mismatch study), per kind; default its prior mean.
TRUTH_KEYS = {
    "stiffness_scale": {"truth": (float, None, "the true scale in the simulation (default: the prior mean)")},
    "tension_scale": {"truth": (float, None, "the true scale in the simulation (default: the prior mean)")},
    "tendon_angle": {"truth_deg": (float, None, "the true error in the simulation (deg; default: the prior mean)")},
    "tendon_offset": {"truth": (float, None, "the true scale in the simulation (default: the prior mean)")},
    "field_scale": {"truth": (float, None, "the true scale in the simulation (default: the prior mean)")},
    "friction_loss": {"truth": (float, None, "the true μ in the simulation (default: the prior mean)")},
}

_OPTIONAL = {("tension_scale", "tendon"), ("precurvature", "twist_sigma"), ("friction_loss", "truth"), ("stiffness_scale", "truth"), ("tension_scale", "truth"),
             ("tendon_angle", "truth_deg"), ("tendon_offset", "truth"), ("field_scale", "truth")}


def parse_parameter_tables(where: str, specs, model, *, truth: bool = False) -> list[dict]:
    """Validate a list of parameter tables (`where` names the list in errors) against
    `model`; with `truth`, the `TRUTH_KEYS` are allowed and a sensor frame is not (a
    simulation runs in the base frame). Returns the tables, defaults filled."""
    if not isinstance(specs, list) or not specs or not all(isinstance(s, dict) for s in specs):
        raise ConfigError(f"{where} must list the uncertain parameters, e.g. [[{where}]] "
                          "kind = \"stiffness_scale\" sigma = 0.5")
    kinds = TRUTH_KEYS if truth else PARAMETER_KEYS
    params = []
    for i, spec in enumerate(specs):
        at = f"{where}[{i}]"
        spec = dict(spec)
        kind = spec.pop("kind", None)
        if kind not in kinds:
            raise ConfigError(f"{at}.kind must be one of {', '.join(kinds)}, got {kind!r}")
        keys = {**PARAMETER_KEYS[kind], **(TRUTH_KEYS[kind] if truth else {})}
        reject_unknown(at, spec, set(keys))
        values = {"kind": kind}
        for k, (t, default, _) in keys.items():
            if k in spec:
                values[k] = check_type(f"{at}.{k}", spec[k], t)
            elif default is None and (kind, k) not in _OPTIONAL:
                raise ConfigError(f"{at}: {kind} needs {k}")
            else:
                values[k] = default
        if kind == "stiffness_scale" and values["part"] not in ("bending", "torsion"):
            raise ConfigError(f"{at}.part must be bending or torsion, got {values['part']!r}")
        if values.get("truth") is not None and kind != "friction_loss" and not values["truth"] > 0:
            raise ConfigError(f"{at}.truth must be a positive scale, got {values['truth']!r}")
        params.append(values)
    for i, values in enumerate(params):
        try:
            parameter(values, model).check(model)
        except (ValueError, TypeError) as error:
            raise ConfigError(f"{where}[{i}]: {error}") from None
    return params


def parameter(values: dict, model):
    """The `cf.calibration` parameter of a validated parameter table."""
    from contforce import calibration as cal

    kind = values["kind"]
    tendon = None if values.get("tendon") is None else values["tendon"] - 1
    if kind == "stiffness_scale":
        return cal.StiffnessScale(values["sigma"], part=values["part"], mean=values["mean"])
    if kind == "tension_scale":
        return cal.TensionScale(values["sigma"], tendon=tendon, mean=values["mean"])
    if kind == "tendon_angle":
        return cal.TendonAngle(tendon, math.radians(values["sigma_deg"]), mean=math.radians(values["mean_deg"]))
    if kind == "tendon_offset":
        return cal.TendonOffset(tendon, values["sigma"], mean=values["mean"])
    if kind == "friction_loss":
        return cal.FrictionLoss(values["sigma"], mean=values["mean"])
    if kind == "load_transmission":
        return cal.LoadTransmission(values["sigma"], mean=values["mean"])
    if kind == "precurvature":
        return cal.Precurvature(values["sigma"], twist_sigma=values["twist_sigma"])
    if kind == "gravity_direction":
        return cal.GravityDirection(math.radians(values["sigma_deg"]))
    if kind == "sensor_frame":
        return cal.SensorFrame(math.radians(values["rotation_sigma_deg"]), values["translation_sigma_mm"] * 1e-3)
    field = values["field"]
    if not hasattr(model, field) or np.ndim(getattr(model, field)) is None:
        raise ValueError(f"the robot has no array field {field!r}")
    return cal.Scale(lambda m: getattr(m, field), values["sigma"], mean=values["mean"], name=f"{field}_scale")


def truth_coordinates(values: dict) -> list[float]:
    """The coordinates u of a parameter table's truth (its prior mean's when unset)."""
    if values["kind"] == "tendon_angle":
        deg = values["mean_deg"] if values.get("truth_deg") is None else values["truth_deg"]
        return [math.radians(deg)]
    if values["kind"] == "friction_loss":
        return [values["mean"] if values.get("truth") is None else values["truth"]]
    scale = values["mean"] if values.get("truth") is None else values["truth"]
    return [math.log(scale)]
