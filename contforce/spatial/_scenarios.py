"""The spatial robot's test scenarios (SI: tensions in N, forces in N)."""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from ..core import Scenario

MN = 1e-3


def spatial_test1(
    num_steps: int = 100,
    tension_high: float = 1.5,
    tension_low: float = 0.5,
    force: Sequence[float] = (30.0, 20.0, -10.0),
    jump_step: int = 10,
) -> Scenario:
    """Spatial test 1, the paper's test 1 in 3-D: tensions
    τ_t = [h (1 − t/(T−1)), l, h t/(T−1), l] (N) sweep the robot from a bend towards +x
    through straight to a bend towards −x; the tip force (world, mN) jumps from 0 to
    `force` at `jump_step`. For the four-tendon default robot."""
    t = np.arange(num_steps) / (num_steps - 1)
    tau = np.stack([tension_high * (1 - t), np.full_like(t, tension_low), tension_high * t,
                    np.full_like(t, tension_low)], axis=1)
    F = np.where((np.arange(num_steps) >= jump_step)[:, None], np.asarray(force, dtype=float) * MN, 0.0)
    return Scenario(jnp.asarray(tau), jnp.asarray(F), name="spatial-test1")


def spatial_test2(
    robot=None,
    num_steps: int = 100,
    tensions: Sequence[float] = (1.5, 0.5, 0.2, 0.5),
    increment: float = 2.0,
    maximum: float = 100.0,
) -> Scenario:
    """Spatial test 2, a force along a stiff direction: the tensions fixed; the tip
    force grows by `increment` mN per step along the unloaded tip tangent R(L) e3 of
    `robot` (default `cf.SpatialTendonRobot()`) up to `maximum` mN (at t = 49), then
    holds."""
    if robot is None:
        from ._robot import SpatialTendonRobot

        robot = SpatialTendonRobot()
    tensions = np.asarray(tensions, dtype=float)
    _, R = robot.tip_pose(jnp.asarray(tensions))
    tangent = np.asarray(R)[:, 2]
    magnitude = np.minimum((np.arange(num_steps) + 1) * increment, maximum) * MN
    tau = np.tile(tensions, (num_steps, 1))
    return Scenario(jnp.asarray(tau), jnp.asarray(magnitude[:, None] * tangent), name="spatial-test2")


#: Standard gravity (m/s²), for the disc-load weight.
GRAVITY = 9.81


def disc_load(
    model=None,
    num_steps: int = 20,
    tensions: Sequence[float] = (1.0, 0.3, 0.2, 0.3),
    mass: float = 0.005,
) -> Scenario:
    """The disc load, a hanging weight: the tensions fixed; a `mass` (kg;
    5 g, 49 mN) hangs from a disc, so the load is its weight along world −x at every
    step. Where it hangs is the `model`'s: a point load (`load="point"`, `load_at` a
    disc, or a candidate of `point_load_candidates`); the load vector is the weight
    (N, 3 components) or, for a model with a known `load_direction`, its magnitude."""
    weight = mass * GRAVITY
    d = 3 if model is None else model.load_dim
    if d == 1:
        load = np.array([weight])
    else:
        load = np.zeros(d)
        load[0] = -weight
    tau = np.tile(np.asarray(tensions, dtype=float), (num_steps, 1))
    return Scenario(jnp.asarray(tau), jnp.asarray(np.tile(load, (num_steps, 1))), name="disc-load")


def distributed_load(
    model,
    num_steps: int = 20,
    tensions: Sequence[float] = (1.0, 0.3, 0.2, 0.3),
    peak: float = 0.5,
    at: float = 0.6,
    spread: float | None = None,
    direction: Sequence[float] = (1.0, 0.5, 0.0),
    onset: int = 5,
) -> Scenario:
    """A load spread along the body (a contact with tissue): the tensions fixed; from
    step `onset` on, a force density on the `model`'s basis (`load="distributed"`):
    coefficients `peak` (N/m) × exp(−(μ_k − at·L)²/2ℓ²) along the world `direction`,
    ℓ = `spread` (m, default the larger of the basis' width and L/8)."""
    from ._loads import DistributedForce

    load = getattr(model, "load", None)
    if not isinstance(load, DistributedForce):
        raise ValueError("the distributed-load scenario needs a robot with load = \"distributed\"")
    L = float(model.length_hint)
    ell = max(load.width, L / 8) if spread is None else float(spread)
    mu = np.asarray(load.centres)
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    coefficients = peak * np.exp(-0.5 * ((mu - at * L) / ell) ** 2)[:, None] * u[None, :]
    F = np.where((np.arange(num_steps) >= onset)[:, None], coefficients.reshape(-1)[None, :], 0.0)
    tau = np.tile(np.asarray(tensions, dtype=float), (num_steps, 1))
    return Scenario(jnp.asarray(tau), jnp.asarray(F), name="distributed-load")
