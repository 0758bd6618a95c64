"""Scenarios as data: the true actuation τ_t and tip force F_t over T steps."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

MNM = 1e-3
MN = 1e-3


class Scenario(eqx.Module):
    """True actuation `tau` (T, n) and load `F` (T, d), SI (for the planar robot N m
    and the tip force in N), one row per step t = 0…T−1."""

    tau: Float[Array, "T n"]
    F: Float[Array, "T d"]
    name: str = eqx.field(static=True, default="scenario")

    def __check_init__(self):
        if self.tau.ndim != 2 or self.F.ndim != 2:
            raise ValueError(
                f"Scenario {self.name!r}: tau must be (T, n) and F (T, d), got {self.tau.shape} and {self.F.shape}"
            )
        if self.tau.shape[0] != self.F.shape[0]:
            raise ValueError(f"Scenario {self.name!r}: tau and F must have the same number of steps")
        if not (np.all(np.isfinite(np.asarray(self.tau))) and np.all(np.isfinite(np.asarray(self.F)))):
            raise ValueError(f"Scenario {self.name!r}: tau and F must be finite")

    @property
    def num_steps(self) -> int:
        return self.tau.shape[0]


def paper_test1(
    num_steps: int = 100,
    tau_start: Sequence[float] = (12.0, 6.0),
    force: Sequence[float] = (30.0, 30.0),
    jump_step: int = 10,
) -> Scenario:
    """Paper test 1 (Figs. 5–6): τ_t = (1 − 2t/(T−1))·τ_start moves the robot from top to
    bottom; F jumps from 0 to `force` at `jump_step`. Inputs in mN m and mN."""
    t = np.arange(num_steps)
    tau = (1 - 2 * t / (num_steps - 1))[:, None] * np.asarray(tau_start) * MNM
    F = np.where((t >= jump_step)[:, None], np.asarray(force) * MN, 0.0)
    return Scenario(jnp.asarray(tau), jnp.asarray(F), name="test1")


def paper_test2(
    num_steps: int = 100,
    tau: Sequence[float] = (12.0, 6.0),
    force_increment: Sequence[float] = (2.0, 2.0),
    force_max: Sequence[float] = (100.0, 100.0),
) -> Scenario:
    """Paper test 2 (Figs. 7–8): τ fixed; F_t = min((t+1)·increment, max), in mN m / mN."""
    t = np.arange(num_steps)
    F = np.minimum((t + 1)[:, None] * np.asarray(force_increment), np.asarray(force_max)) * MN
    tau_t = np.tile(np.asarray(tau) * MNM, (num_steps, 1))
    return Scenario(jnp.asarray(tau_t), jnp.asarray(F), name="test2")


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
