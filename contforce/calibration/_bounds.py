r"""The Cramér–Rao bound on the load when the model's parameters are uncertain.

A measurement of a `Setup` at coordinates $u$ of its parameters is
$z = [h(\tau, F, u) \oplus v_p;\ \tau + v_\tau]$, $v \sim N(0, Q)$, $h$ the output in
the sensor's frame. With $A = \begin{bmatrix} J & C & J_u \\ I & 0 & 0 \end{bmatrix}$
(J = ∂h/∂τ, C = ∂h/∂F, $J_u$ = ∂h/∂u, exact by forward-mode differentiation), each
measurement's information on (F, u) is the Schur complement of $A^\top Q^{-1} A$ that
marginalises its own unknown τ; over T measurements (a trajectory τ_t, or repeats of
one configuration) these add, and the parameters' prior adds
$\mathrm{diag}(\sigma^{-2})$ on u (the Bayesian information of the joint problem).
The bound on F is the load block of its inverse; with u known it is `cf.force_crlb`'s.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..core import RESULTS, check_covariance, first_failure, psd_solve, symmetrize, with_finite_check
from ._parameters import AbstractParameter, Setup, setup_at


class ParameterLinearization(eqx.Module):
    """The sensor-frame output `value` of a setup, J = ∂h/∂τ (dim, n), C = ∂h/∂F (dim,
    d) and J_u = ∂h/∂u (dim, p) in the output's tangent space, and the `result`."""

    value: Float[Array, " size"]
    J: Float[Array, "dim n"]
    C: Float[Array, "dim d"]
    J_u: Float[Array, "dim p"]
    result: RESULTS


def linearize_parameters(setup: Setup, parameters: Sequence[AbstractParameter], actuation, load,
                         u=None) -> ParameterLinearization:
    """The setup's output at (τ, F) with the parameters at `u` (default their prior
    mean) and its Jacobians with respect to τ, F and u (see the module docstring),
    never raising: a failed solve is reported in `result`."""
    parameters = tuple(parameters)
    u = (jnp.concatenate([p.prior_mean(setup) for p in parameters]) if u is None
         else jnp.asarray(u, dtype=float))
    return _linearize(setup, parameters, jnp.asarray(actuation, dtype=float), jnp.asarray(load, dtype=float), u)


@eqx.filter_jit
def _linearize(setup, parameters, tau, F, u):
    space = setup.model.output_space

    def output(t, f, v):
        s = setup_at(setup, parameters, v)
        pred = s.model.predict(s.tension_scale * t, f)
        return s.to_sensor(pred.value), pred.result

    value, result = output(tau, F, u)

    def tangent(t, f, v):
        return space.residual(output(t, f, v)[0], value)

    J, C, J_u = jax.jacfwd(tangent, argnums=(0, 1, 2))(tau, F, u)
    return ParameterLinearization(value, J, C, J_u, result)


class ParameterBound(eqx.Module):
    """The load's Cramér–Rao bounds with uncertain parameters (`force_crlb`).

    **Fields:** `known` (d, d): the bound with the parameters known (N²);
    `unknown` (d, d): with every parameter unknown under its prior; `each` (q, d, d):
    with only parameter k unknown (q parameters, in the order given); `names` (q,);
    `cost` (q,): the RMS bound's increase (N) when parameter k alone is unknown
    (`√tr each[k] − √tr known`: what its uncertainty costs); `sigma_gradient` (p,):
    ∂√tr(unknown)/∂σ for each prior σ (N per unit of σ: what to calibrate first)."""

    known: Float[Array, "d d"]
    unknown: Float[Array, "d d"]
    each: Float[Array, "q d d"]
    names: tuple[str, ...] = eqx.field(static=True)
    cost: Float[Array, " q"]
    sigma_gradient: Float[Array, " p"]
    result: RESULTS


def force_crlb(setup: Setup, parameters: Sequence[AbstractParameter], actuation, load, Q, *,
               num_measurements: int = 1, u=None) -> ParameterBound:
    """The bound on the load from measurements at `actuation`: (n,) for
    `num_measurements` measurements of one configuration, or (T, n) for one
    measurement at each of T configurations, each with covariance Q and its own unknown
    τ; the parameters at `u` (default their prior mean) with their priors. `load` (d,)
    is a static load; a (T, d) load is a trajectory (a scenario's `F`): each run of
    equal rows is one unknown load, the parameters are shared by all of them, and the
    bound is on the last run's (what a filter tracking the load reports at the end).
    See the module docstring."""
    parameters = tuple(parameters)
    model = setup.model
    check_covariance("force_crlb: Q", Q, model.measurement_space.dim)
    tau = np.asarray(actuation, dtype=float)
    tau = tau[None] if tau.ndim == 1 else tau
    if tau.ndim != 2 or tau.shape[1] != model.num_actuators:
        raise ValueError(f"force_crlb: actuation must have shape ({model.num_actuators},) or (T, "
                         f"{model.num_actuators}), got {np.shape(actuation)}")
    if int(num_measurements) < 1:
        raise ValueError(f"force_crlb: num_measurements must be >= 1, got {num_measurements!r}")
    F = np.asarray(load, dtype=float)
    d = model.load_dim
    if F.shape == (d,):
        F = np.broadcast_to(F, (tau.shape[0], d))
    elif F.shape != (tau.shape[0], d):
        raise ValueError(f"force_crlb: load must have shape ({d},) or ({tau.shape[0]}, {d}), got {np.shape(load)}")
    # the runs of equal loads, numbered 0 … S−1 (the last one's load is bounded)
    segment = np.concatenate([[0], np.cumsum(np.any(F[1:] != F[:-1], axis=1))])
    u = (jnp.concatenate([p.prior_mean(setup) for p in parameters]) if u is None
         else jnp.asarray(u, dtype=float))
    sigma = jnp.concatenate([p.prior_sigma(model) for p in parameters])
    dims = tuple(p.dim(model) for p in parameters)
    names = tuple(type(p).__name__ if p.dim(model) > 1 else p.names(model)[0] for p in parameters)
    return _force_crlb(setup, parameters, jnp.asarray(tau), jnp.asarray(F), jnp.asarray(Q, dtype=float),
                       float(num_measurements), u, sigma, dims, names, jnp.asarray(segment),
                       int(segment[-1]) + 1)


@eqx.filter_jit
def _force_crlb(setup, parameters, taus, Fs, Q, N, u, sigma, dims, names, segment, num_segments: int):
    lins = jax.vmap(lambda t, f: _linearize(setup, parameters, t, f, u))(taus, Fs)
    model = setup.model
    n, d, p = model.num_actuators, model.load_dim, u.shape[0]
    S = num_segments

    def step_info(J, C, J_u):
        A_u = jnp.concatenate([J_u, jnp.zeros((n, p), J_u.dtype)], axis=0)
        A = jnp.concatenate([model.measurement_jacobian(J, C), A_u], axis=1)
        info = A.T @ psd_solve(Q, A)
        I_tt, I_tx, I_xx = info[:n, :n], info[:n, n:], info[n:, n:]
        return symmetrize(I_xx - I_tx.T @ psd_solve(I_tt, I_tx))

    infos = N * jax.vmap(step_info)(lins.J, lins.C, lins.J_u)  # (T, d + p, d + p) on (F_t, u)
    # Each step's information placed on (F_0 … F_{S−1}, u): its run's load and the parameters.
    rows = jnp.concatenate([(segment * d)[:, None] + jnp.arange(d)[None, :],
                            jnp.broadcast_to(S * d + jnp.arange(p), (segment.shape[0], p))], axis=1)
    place = jax.nn.one_hot(rows, S * d + p, dtype=infos.dtype)  # (T, d + p, S d + p)
    info = jnp.einsum("tai,tab,tbj->ij", place, infos, place)
    last = jnp.arange((S - 1) * d, S * d)
    others = jnp.arange(S * d + p)[:(S - 1) * d]  # the earlier runs' loads, always unknown
    I_FF = info[last][:, last]

    def bound(sig, free):
        """The last load's block of the inverse with the parameter coordinates `free`
        unknown (the others known: dropped from the Schur complement)."""
        m = jnp.concatenate([jnp.ones(others.shape[0], info.dtype), free.astype(info.dtype)])
        rest = jnp.concatenate([others, S * d + jnp.arange(p)])
        I_rr = info[rest][:, rest] * m[:, None] * m[None, :]
        I_rr = I_rr + jnp.diag(jnp.concatenate([jnp.zeros(others.shape[0], info.dtype),
                                                jnp.where(free, 1 / sig**2, 1.0)]))
        I_Fr = info[last][:, rest] * m[None, :]
        return symmetrize(jnp.linalg.inv(I_FF - I_Fr @ psd_solve(I_rr, I_Fr.T)))

    everything = jnp.ones(p, bool)
    known = symmetrize(jnp.linalg.inv(I_FF))
    unknown = bound(sigma, everything)
    starts = np.cumsum((0,) + dims)
    each = jnp.stack([bound(sigma, (jnp.arange(p) >= a) & (jnp.arange(p) < b)) for a, b in zip(starts[:-1],
                                                                                            starts[1:])])
    rms = lambda B: jnp.sqrt(jnp.trace(B))  # noqa: E731
    grad = jax.grad(lambda s: rms(bound(s, everything)))(sigma)
    status = with_finite_check(first_failure(lins.result), unknown, grad)
    return ParameterBound(known, unknown, each, names, jax.vmap(rms)(each) - rms(known), grad, status)
