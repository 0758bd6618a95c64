"""Noisy measurements z_t = [g(τ_t, F_t); τ_t] + v_t of a scenario."""

import jax
import jax.numpy as jnp

from ..mechanics import PlanarTendonRobot, solve_rod
from ._scenarios import Scenario


def true_measurements(robot: PlanarTendonRobot, scenario: Scenario):
    """The noise-free z_t (T, 3+n) and the solver status of each step."""
    sol = jax.vmap(lambda t, f: solve_rod(robot, t, f))(scenario.tau, scenario.F)
    return jnp.concatenate([sol.tip_pose, scenario.tau], axis=1), sol.converged


def simulate_measurements(key, z_true, Q, num_average: int = 1):
    """Draw noisy measurements: at each step the mean of `num_average` independent
    samples of z_true + v, v ~ N(0, Q) (so the noise covariance is Q/num_average).

    `key` is a `jax.random` key; the draw is a pure function of it."""
    T, m = z_true.shape
    L = jnp.linalg.cholesky(Q)
    normals = jax.random.normal(key, (T, num_average, m), dtype=z_true.dtype)
    noise = jnp.mean(normals @ L.T, axis=1)
    return z_true + noise
