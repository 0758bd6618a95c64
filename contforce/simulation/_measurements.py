"""Noisy measurements z_t = [g(τ_t, F_t) ⊕ v_p; τ_t + v_τ] of a scenario."""

import jax
import jax.numpy as jnp

from ..core import Scenario


def true_measurements(model, scenario: Scenario):
    """The noise-free z_t (T, m) and whether each step's model solve succeeded; the
    truth comes from the model's `predict`."""
    check_scenario(model, scenario)
    pred = jax.vmap(model.predict)(scenario.tau, scenario.F)
    return jax.vmap(model.measurement)(pred.value, scenario.tau), pred.ok


def check_scenario(model, scenario: Scenario) -> None:
    """Raise a ValueError if the scenario's actuation or load does not fit the model."""
    n, d = model.num_actuators, model.load_dim
    if scenario.tau.shape[1] != n or scenario.F.shape[1] != d:
        raise ValueError(
            f"scenario {scenario.name!r}: the model has {n} actuators and a {d}-component load, "
            f"the scenario's tau is {scenario.tau.shape} and F {scenario.F.shape}")


def simulate_measurements(key, z_true, Q, num_average=1, space=None):
    """Draw noisy measurements: at each step the mean of `num_average` independent
    samples of z_true ⊕ v, v ~ N(0, Q) (in the tangent space of `space`, a model's
    `measurement_space`; default a vector space, where ⊕ is +).

    The mean of N independent N(0, Q) samples is exactly N(0, Q/N), so it is drawn
    as one Gaussian with that covariance: the same distribution at a fraction of the
    cost (on a manifold, the noise's tangent-space mean), and `num_average` may be a
    traced value (one compilation for every N). `key` is a `jax.random` key; the
    draw is a pure function of it."""
    Q = jnp.asarray(Q, dtype=z_true.dtype)
    T, m = z_true.shape[0], Q.shape[0]
    L = jnp.linalg.cholesky(Q / num_average)
    noise = jax.random.normal(key, (T, m), dtype=z_true.dtype) @ L.T
    if space is None:
        return z_true + noise
    return jax.vmap(space.retract)(z_true, noise)
