r"""Cramér–Rao lower bounds on the tip force.

One measurement $z = [g(\tau, F) \oplus v_p;\ \tau + v_\tau]$, $v \sim N(0, Q)$ (on
any `cf.AbstractForceModel`, Q and J, C in the measurement's tangent space), with τ
and F both unknown: the Fisher information of $(\tau, F)$ is $A^\top Q^{-1} A$ with
$A = \begin{bmatrix} J & C \\ I & 0 \end{bmatrix}$, and the bound on F is the force
block of its inverse, i.e. the inverse of the Schur complement

$$\mathcal I_F = A_F^\top Q^{-1} A_F - A_F^\top Q^{-1} A_\tau
   (A_\tau^\top Q^{-1} A_\tau)^{-1} A_\tau^\top Q^{-1} A_F .$$

Over a trajectory with a static force and a new unknown τ_t at every step, the
informations $\mathcal I_{F,t}$ add. Everything is differentiable in Q, τ, F and the
robot's parameters (J and C come from `jax.jacfwd`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..core import concrete, psd_solve, symmetrize


def force_information(model, tau, F, Q) -> Float[Array, "d d"]:
    """The Fisher information on F (d, d) from one measurement, τ marginalised (SI,
    1/N²). Differentiable with `jax.grad` and `jax.jacfwd` (the model's solver
    supports both by default)."""
    n = model.num_actuators
    lin = model.linearize(jnp.asarray(tau, dtype=float), jnp.asarray(F, dtype=float))
    A = model.measurement_jacobian(lin.J, lin.C)
    info = A.T @ psd_solve(jnp.asarray(Q, dtype=float), A)
    I_tt, I_tF, I_FF = info[:n, :n], info[:n, n:], info[n:, n:]
    return symmetrize(I_FF - I_tF.T @ psd_solve(I_tt, I_tF))


def force_crlb(model, tau: ArrayLike, F: ArrayLike, Q: ArrayLike, num_measurements: int | ArrayLike = 1):
    """The Cramér–Rao bound (d, d), in N², on F from `num_measurements` independent
    measurements z = [g(τ, F) ⊕ v_p; τ + v_τ], v ~ N(0, Q) at the same (τ, F)."""
    info = force_information(model, tau, F, Q) * num_measurements
    return symmetrize(jnp.linalg.inv(info))


def trajectory_force_crlb(model, taus: ArrayLike, F: ArrayLike, Q: ArrayLike):
    """The bound (d, d), in N², on a static force F seen over a trajectory τ_t (T, n),
    one measurement per step with covariance Q and each step's τ_t unknown (measured).
    Compiled once per model structure and T."""
    taus = jnp.asarray(taus, dtype=float)
    return _trajectory_crlb(model, taus, jnp.asarray(F, dtype=float), jnp.asarray(Q, dtype=float),
                            jnp.asarray(0))


def scenario_force_crlb(model, scenario, Q, static_from: int, prior=None):
    """The trajectory bound (d, d), in N² (its `cf.rms` is the RMS force σ, N), for a
    scenario whose force is static from step `static_from` to the end: τ_t over those
    steps and the final F. `static_from` is a traced value: one compiled program serves
    every `static_from` and every scenario of the same length. With a `prior`
    covariance of the load (d, d), the Bayesian bound: its inverse added to the
    information (for a load the data leave partly unobserved, a distributed load)."""
    T = scenario.tau.shape[0]
    start = concrete(static_from)
    if start is not None and not (start.shape == () and 0 <= int(start) < T):
        raise ValueError(f"scenario_force_crlb: static_from must be a step in 0..{T - 1}, got {static_from!r}")
    prior_info = None if prior is None else jnp.linalg.inv(jnp.asarray(prior, dtype=float))
    return _trajectory_crlb(model, jnp.asarray(scenario.tau, dtype=float), jnp.asarray(scenario.F[-1], dtype=float),
                            jnp.asarray(Q, dtype=float), jnp.asarray(static_from), prior_info)


@eqx.filter_jit
def _trajectory_crlb(model, taus, F, Q, start, prior_info=None):
    """The bound from the steps t >= `start` of `taus` (the others masked out), with a
    prior's information if given."""
    infos = jax.vmap(lambda t: force_information(model, t, F, Q))(taus)
    use = jnp.arange(taus.shape[0]) >= start
    info = jnp.sum(jnp.where(use[:, None, None], infos, 0.0), axis=0)
    if prior_info is not None:
        info = info + prior_info
    return symmetrize(jnp.linalg.inv(info))


def rms(cov) -> Array:
    """The RMS error √trace(cov) of a force covariance (N)."""
    return jnp.sqrt(jnp.trace(cov))
