"""Scenarios from plain data (a config's table): profiles of the actuation and the load."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np
from ..core import Scenario

MNM = 1e-3
MN = 1e-3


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


def scenario_from_spec(spec: Mapping[str, Any], num_tendons: int = 2, load_dim: int = 2) -> Scenario:
    """Build a scenario from plain data (e.g. a TOML table), without code changes.

    `spec = {"name": ..., "steps": T, "tau": [profile, ...], "force": [profile, ...]}`;
    each list of profiles is summed, with `num_tendons` actuator and `load_dim` load
    components (a model's `num_actuators` and `load_dim`). Profiles (values in mN m
    for τ, mN for F):
    `{"kind": "hold", "value": [..]}`, `{"kind": "step", "at": t, "value": [..]}`,
    `{"kind": "ramp", "from": [..], "to": [..], "start": t0, "stop": t1}` (held
    outside [t0, t1]), `{"kind": "sinusoid", "amplitude": [..], "period": steps,
    "phase": rad}`. Example, paper test 1:
    `{"steps": 100, "tau": [{"kind": "ramp", "from": [12, 6], "to": [-12, -6]}],
    "force": [{"kind": "step", "at": 10, "value": [30, 30]}]}`.
    """
    unknown = set(spec) - {"name", "steps", "tau", "force"}
    if unknown:
        raise ValueError(f"scenario: unknown key(s) {sorted(unknown)}")
    steps = spec.get("steps")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"scenario.steps must be a positive integer, got {steps!r}")
    t = np.arange(steps)
    name = str(spec.get("name", "scenario"))
    out = {}
    for key, width, unit in (("tau", num_tendons, MNM), ("force", load_dim, MN)):
        total = np.zeros((steps, width))
        for i, prof in enumerate(spec.get(key, [])):
            total = total + _profile(prof, t, width, f"scenario.{key}[{i}]")
        out[key] = total * unit
    return Scenario(jnp.asarray(out["tau"]), jnp.asarray(out["force"]), name=name)
