"""Scenarios from plain data (a config's table): profiles of the actuation and the load."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np
from ..core import Scenario


_PROFILE_KEYS = {
    "hold": {"value"},
    "ramp": {"start", "stop", "from", "to"},
    "step": {"at", "value"},
    "sinusoid": {"amplitude", "period", "phase"},
}


def _profile(spec: Mapping[str, Any], t: np.ndarray, width: int, where: str) -> np.ndarray:
    kind = spec.get("kind")
    if kind not in _PROFILE_KEYS:
        raise ValueError(f"{where}.kind must be one of {sorted(_PROFILE_KEYS)}, got {kind!r}")
    unknown = set(spec) - _PROFILE_KEYS[kind] - {"kind"}
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)} for kind {kind!r}")

    def vec(key, default=None):
        if key not in spec:
            if default is None:
                raise ValueError(f"{where}.{key} is required for kind {kind!r}")
            return np.asarray(default, dtype=float)
        v = np.asarray(spec[key], dtype=float)
        if v.shape != (width,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{where}.{key} must be {width} finite numbers, got {spec[key]!r}")
        return v

    T = len(t)
    if kind == "hold":
        return np.tile(vec("value"), (T, 1))
    if kind == "step":
        return np.where((t >= int(spec["at"]))[:, None], vec("value"), 0.0)
    if kind == "ramp":
        start, stop = int(spec.get("start", 0)), int(spec.get("stop", T - 1))
        if stop <= start:
            raise ValueError(f"{where}: ramp needs stop > start, got {start}, {stop}")
        frac = np.clip((t - start) / (stop - start), 0.0, 1.0)[:, None]
        return vec("from", np.zeros(width)) + frac * (vec("to") - vec("from", np.zeros(width)))
    period = float(spec["period"])
    if period <= 0:
        raise ValueError(f"{where}.period must be positive")
    return vec("amplitude") * np.sin(2 * np.pi * t / period + float(spec.get("phase", 0.0)))[:, None]


#: SI per unit of a scenario table's profile values, by the unit its key ends in.
UNITS = {"mNm": 1e-3, "Nm": 1.0, "mN": 1e-3, "N": 1.0}
_RENAMED = {"tau": "the actuation's key with its unit (tau_mNm for tendon moments, tension_N for tensions)",
            "force": "force_mN"}


def scenario_keys(actuation: str = "tau_mNm", load: str = "force_mN") -> dict:
    """The keys of a scenario table, `{key: (type, default, meaning)}`: `steps` and the
    lists of actuation and load profiles, whose names end in their unit."""
    a_unit, l_unit = actuation.rsplit("_", 1)[-1], load.rsplit("_", 1)[-1]
    return {
        "steps": (int, None, "the number of steps (required)"),
        actuation: (list, [], f"actuation profiles, summed; values in {_spelled(a_unit)} per actuator"),
        load: (list, [], f"load profiles, summed; values in {_spelled(l_unit)} per load component "
                         "(a wrench's moment components in mN m)"),
    }


def _spelled(unit: str) -> str:
    return {"mNm": "mN m", "Nm": "N m"}.get(unit, unit)


def scenario_from_spec(spec: Mapping[str, Any], num_tendons: int = 2, load_dim: int = 2, *,
                       actuation: str = "tau_mNm", load: str = "force_mN") -> Scenario:
    """Build an SI `cf.Scenario` from plain data in config units (e.g. a TOML table).

    `spec = {"name": ..., "steps": T, actuation: [profile, ...], load: [profile, ...]}`,
    where the keys `actuation` (default `"tau_mNm"`: tendon moments in mN m; the
    spatial robot's `"tension_N"`) and `load` (default `"force_mN"`) end in the unit
    of their values (`mNm`, `Nm`, `mN` or `N`). Each list of profiles is summed, with
    `num_tendons` actuator and `load_dim` load components (a model's `num_actuators`
    and `load_dim`). Profiles:
    `{"kind": "hold", "value": [..]}`, `{"kind": "step", "at": t, "value": [..]}`,
    `{"kind": "ramp", "from": [..], "to": [..], "start": t0, "stop": t1}` (held
    outside [t0, t1]), `{"kind": "sinusoid", "amplitude": [..], "period": steps,
    "phase": rad}`. Example, paper test 1:
    `{"steps": 100, "tau_mNm": [{"kind": "ramp", "from": [12, 6], "to": [-12, -6]}],
    "force_mN": [{"kind": "step", "at": 10, "value": [30, 30]}]}`.
    """
    for key in (actuation, load):
        if key.rsplit("_", 1)[-1] not in UNITS or "_" not in key:
            raise ValueError(f"scenario: the key {key!r} must end in its unit, one of {', '.join(UNITS)}")
    renamed = [k for k in spec if k in _RENAMED and k not in (actuation, load)]
    if renamed:
        raise ValueError(f"scenario: {renamed[0]!r} is now {_RENAMED[renamed[0]]}: a key says its unit")
    unknown = set(spec) - {"name", "steps", actuation, load}
    if unknown:
        raise ValueError(f"scenario: unknown key(s) {sorted(unknown)} (known: steps, {actuation}, {load})")
    steps = spec.get("steps")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"scenario.steps must be a positive integer, got {steps!r}")
    t = np.arange(steps)
    name = str(spec.get("name", "scenario"))
    out = {}
    for key, width in ((actuation, num_tendons), (load, load_dim)):
        total = np.zeros((steps, width))
        for i, prof in enumerate(spec.get(key, [])):
            total = total + _profile(prof, t, width, f"scenario.{key}[{i}]")
        out[key] = total * UNITS[key.rsplit("_", 1)[-1]]
    return Scenario(jnp.asarray(out[actuation]), jnp.asarray(out[load]), name=name)
