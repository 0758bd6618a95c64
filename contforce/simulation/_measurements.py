"""Noisy measurements z_t = [g(τ_t, F_t); τ_t] + v_t of a scenario."""

import jax
import jax.numpy as jnp

from ..mechanics import PlanarTendonRobot
from ._scenarios import Scenario


def true_measurements(robot: PlanarTendonRobot, scenario: Scenario):
    """The noise-free z_t (T, 3+n) and whether each step's model solve succeeded; the
    truth comes from the model's `predict`."""
    p, ok = jax.vmap(robot.predict)(scenario.tau, scenario.F)
    return jnp.concatenate([p, scenario.tau], axis=1), ok


def simulate_measurements(key, z_true, Q, num_average=1):
    """Draw noisy measurements: at each step the mean of `num_average` independent
    samples of z_true + v, v ~ N(0, Q).

    The mean of N independent N(0, Q) samples is exactly N(0, Q/N), so it is drawn
    as one Gaussian with that covariance: the same distribution at a fraction of the
    cost, and `num_average` may be a traced value (one compilation for every N).
    `key` is a `jax.random` key; the draw is a pure function of it."""
    T, m = z_true.shape
    L = jnp.linalg.cholesky(jnp.asarray(Q, dtype=z_true.dtype) / num_average)
    normals = jax.random.normal(key, (T, m), dtype=z_true.dtype)
    return z_true + normals @ L.T
