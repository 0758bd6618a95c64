"""The spatial scenarios of SPATIAL.md, section 7 (SI: tensions in N, forces in N)."""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from ..simulation import Scenario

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
