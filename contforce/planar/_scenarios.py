"""The paper's two test scenarios of the planar robot."""

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from ..core import Scenario

MNM = 1e-3
MN = 1e-3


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
