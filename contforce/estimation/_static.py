r"""Batch MAP of a static load, its Laplace evidence, and Bayesian comparison of
candidate models (which disc a weight hangs from).

N measurements $z_1 \dots z_N$ are taken at one static actuation $\tau$ (unknown,
measured with the rest) under one static load $F$ (prior $N(F_0, P_{F,0})$):

$$(\hat\tau, \hat F) = \arg\min_{\tau, F}\ \sum_{i=1}^N
   \big\|z_i \ominus [g(\tau, F); \tau]\big\|^2_{Q^{-1}} + \|F - F_0\|^2_{P_{F,0}^{-1}},$$

solved by Levenberg–Marquardt on the whitened residuals, in the measurement's tangent
space (log-map residuals on a manifold): one model linearisation per iteration serves
all N measurements. With
$A$ the measurement's tangent Jacobian at the MAP and $\mathcal I = N A^\top Q^{-1} A +
\mathrm{blockdiag}(0, P_{F,0}^{-1})$, the Laplace approximation of the evidence is

$$\log p(z_{1:N}) \approx -\tfrac12 \chi^2 - \tfrac12\|\hat F - F_0\|^2_{P_{F,0}^{-1}}
  - \tfrac N2 \log|2\pi Q| - \tfrac12\log|2\pi P_{F,0}| + \tfrac{n+d}2 \log 2\pi
  - \tfrac12 \log|\mathcal I| ,$$

relative to a flat prior of unit density on τ (the same for every model with the same
actuators, so it cancels between candidates); it is exact for a linear model
(`cf.LinearForceModel`). The covariance of $(\hat\tau, \hat F)$ is $\mathcal I^{-1}$.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, Float, Int

from ..core import check_covariance, symmetrize
from ..core import check_model
from ..core import RESULTS, with_finite_check
from ._base import as_matrix, as_vector


class StaticLoadEstimate(eqx.Module):
    """The batch MAP of a static load (`static_load_map`).

    **Fields:** `F` (d,) and `F_cov` (d, d): the load and its Laplace covariance (SI);
    `actuation` (n,) and `actuation_cov` (n, n): likewise for τ; `log_evidence`: the
    Laplace log marginal likelihood (see the module docstring); `chi2`: the
    measurements' whitened squared residual at the MAP; `result`: a `cf.RESULTS` (the values are not valid unless successful).
    """

    F: Float[Array, " d"]
    F_cov: Float[Array, "d d"]
    actuation: Float[Array, " n"]
    actuation_cov: Float[Array, "n n"]
    log_evidence: Float[Array, ""]
    chi2: Float[Array, ""]
    result: RESULTS

    @property
    def ok(self):
        return self.result == RESULTS.successful


def static_load_map(model, zs: Float[Array, "N m"], Q: Float[Array, "mt mt"], *, P_F0=0.2**2, F0=0.0,
                    max_iterations: int = 50, tolerance: float = 1e-8) -> StaticLoadEstimate:
    """The MAP of a static load and actuation from N measurements `zs` (N, m) of
    covariance `Q` each (see the module docstring), with its covariance and Laplace
    evidence. `P_F0` (a (d, d) matrix or a variance per axis, N²) and `F0` are the
    load's prior (default (0.2 N)², 0).

    Solved by Levenberg–Marquardt from τ = the measurements' mean and F = F0: each
    iteration is one model linearisation (`model.linearize`, shared by all N
    measurements) at a trial point, accepted if it lowers the cost (then the damping
    falls tenfold; a failed solve or a higher cost is rejected and the damping rises
    tenfold), so a poorly observed load (a tip force along the backbone) cannot run
    off to where the model has no solution. It stops when the Gauss–Newton step at the
    best point is below `tolerance` in the posterior metric (δxᵀ𝓘δx), after at most
    `max_iterations` linearisations. Never raises inside jit or vmap: a failed model
    solve at the start, or no convergence (`RESULTS.map_failed`), is reported in
    `result`. Without convergence the values are those of the best point reached (its
    cost is above the optimum's, so its evidence is a low estimate): a weakly observed
    load on a strongly nonlinear model (an axial force near buckling) can make
    Gauss–Newton crawl along a curved valley."""
    check_model(model)
    d = model.load_dim
    space = model.measurement_space
    zs = jnp.asarray(zs, dtype=float)
    if zs.ndim == 1:
        zs = zs[None]
    if zs.ndim != 2 or zs.shape[1] != space.size:
        raise ValueError(f"static_load_map: zs must have shape (N, {space.size}) (measurements of "
                         f"{', '.join(space.coordinate_names)}), got shape {zs.shape}")
    if int(max_iterations) < 1:
        raise ValueError(f"static_load_map: max_iterations must be >= 1, got {max_iterations!r}")
    check_covariance("static_load_map: Q", Q, space.dim)
    P_F0, F0 = as_matrix(P_F0, d), as_vector(F0, d)
    check_covariance("static_load_map: P_F0", P_F0, d)
    return _static_load_map(model, zs, jnp.asarray(Q, dtype=float), P_F0, F0, int(max_iterations),
                            jnp.asarray(tolerance, dtype=float))


@eqx.filter_jit
def _static_load_map(model, zs, Q, P_F0, F0, max_iterations: int, tolerance):
    """The compiled part of `static_load_map`: one program per model structure, shape
    of `zs` and `max_iterations`."""
    n, d = model.num_actuators, model.load_dim
    k = n + d
    L_P = jnp.linalg.cholesky(symmetrize(P_F0))
    problem = _MapProblem(model, zs, jnp.linalg.cholesky(symmetrize(Q)), L_P,
                          jnp.zeros((k, k)).at[n:, n:].set(jsl.cho_solve((L_P, True), jnp.eye(d))), F0)
    best, result = _levenberg_marquardt(problem, max_iterations, tolerance)
    return _estimate(problem, best, result)


class _MapProblem(eqx.Module):
    """The static-load MAP's data: the model, the N measurements, the Cholesky
    factors of Q and of the load prior, the prior's information on x = [τ, F] and
    its mean."""

    model: object
    zs: Float[Array, "N m"]
    L_Q: Float[Array, "mt mt"]
    L_P: Float[Array, "d d"]
    prior_info: Float[Array, "k k"]
    F0: Float[Array, " d"]


def _whiten(L, r):
    return jsl.solve_triangular(L, r, lower=True)


def _evaluate(p: _MapProblem, x):
    """The cost, whitened residuals, information and gradient at x = [τ, F] (one
    model linearisation)."""
    model, n = p.model, p.model.num_actuators
    tau, F = x[:n], x[n:]
    lin = model.linearize(tau, F)
    h = model.measurement(lin.value, tau)
    r = _whiten(p.L_Q, jax.vmap(lambda z: model.residual(z, h))(p.zs).T).T  # (N, mt)
    A = _whiten(p.L_Q, model.measurement_jacobian(lin.J, lin.C))
    r_p = _whiten(p.L_P, F - p.F0)
    info = symmetrize(p.zs.shape[0] * A.T @ A + p.prior_info)
    grad = A.T @ jnp.sum(r, axis=0) - jnp.concatenate([jnp.zeros(n), jsl.cho_solve((p.L_P, True), F - p.F0)])
    cost = 0.5 * (jnp.sum(r**2) + jnp.sum(r_p**2))
    result = with_finite_check(lin.result, cost, info, grad)
    return _Point(x, cost, r, r_p, info, grad), result


def _gauss_newton_step(point, damping):
    scaled = point.info + damping * jnp.diag(jnp.diag(point.info))
    return jsl.cho_solve((jnp.linalg.cholesky(scaled), True), point.grad)


def _levenberg_marquardt(p: _MapProblem, max_iterations: int, tolerance: float):
    """The damped Gauss–Newton loop of `static_load_map`: `(best point, result)`."""
    model = p.model
    n, d, N, mt = model.num_actuators, model.load_dim, p.zs.shape[0], model.measurement_space.dim

    def small(point):
        step = _gauss_newton_step(point, 0.0)
        return step @ point.info @ step < tolerance

    def cond(carry):
        i, _, _, _, done = carry
        return (i < max_iterations) & ~done

    def body(carry):
        i, best, damping, result, _ = carry
        trial_x = jnp.where(i == 0, best.x, best.x + _gauss_newton_step(best, damping))
        trial, trial_result = _evaluate(p, trial_x)
        accept = (trial_result == RESULTS.successful) & ((i == 0) | (trial.cost < best.cost))
        best = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), trial, best)
        result = RESULTS.where(i == 0, trial_result, result)
        damping = jnp.where(i == 0, damping, jnp.where(accept, damping / 10, damping * 10))
        failed = result != RESULTS.successful
        return i + 1, best, damping, result, failed | small(best)

    taus = jax.vmap(lambda z: model.split_measurement(z)[1])(p.zs)
    x0 = jnp.concatenate([jnp.mean(taus, axis=0), p.F0])
    blank = _Point(x0, jnp.inf, jnp.zeros((N, mt)), jnp.zeros(d), jnp.eye(n + d), jnp.zeros(n + d))
    init = (jnp.array(0), blank, jnp.asarray(1e-3), RESULTS.successful, jnp.array(False))
    _, best, _, result, _ = jax.lax.while_loop(cond, body, init)
    return best, RESULTS.where((result == RESULTS.successful) & ~small(best), RESULTS.map_failed, result)


def _estimate(p: _MapProblem, best, result) -> StaticLoadEstimate:
    """The estimate at the best point: its Laplace covariance and evidence."""
    n, d, N, mt = p.model.num_actuators, p.model.load_dim, p.zs.shape[0], p.model.measurement_space.dim
    k = n + d
    L_I = jnp.linalg.cholesky(best.info)
    cov = symmetrize(jsl.cho_solve((L_I, True), jnp.eye(k)))
    chi2 = jnp.sum(best.r**2)
    log2pi = jnp.log(2 * jnp.pi)
    logdet = lambda L: 2 * jnp.sum(jnp.log(jnp.diag(L)))  # noqa: E731
    log_evidence = (-0.5 * chi2 - 0.5 * jnp.sum(best.r_p**2) - 0.5 * N * (mt * log2pi + logdet(p.L_Q))
                    - 0.5 * (d * log2pi + logdet(p.L_P)) + 0.5 * k * log2pi - 0.5 * logdet(L_I))
    x = best.x
    result = with_finite_check(result, x, cov, log_evidence)
    return StaticLoadEstimate(x[n:], cov[n:, n:], x[:n], cov[:n, :n], log_evidence, chi2, result)


class _Point(eqx.Module):
    x: Array
    cost: Array
    r: Array
    r_p: Array
    info: Array
    grad: Array


class ModelComparison(eqx.Module):
    """Bayesian comparison of K candidate models of one data set (`compare_models`).

    **Fields:** `log_evidence` (K,): each candidate's Laplace log evidence (−inf where
    its model solve failed; at the best point reached, a low estimate, where its MAP
    did not converge: see `estimates.result`); `posterior` (K,): the candidates'
    posterior probabilities;
    `estimates`: each candidate's `StaticLoadEstimate`, stacked along a leading axis
    of K."""

    log_evidence: Float[Array, " K"]
    posterior: Float[Array, " K"]
    estimates: StaticLoadEstimate

    @property
    def best(self) -> Int[Array, ""]:
        """The index of the most probable candidate."""
        return jnp.argmax(self.posterior, axis=-1)


def compare_models(models: Sequence, zs: Float[Array, "N m"], Q: Float[Array, "mt mt"], *,
                   prior: Float[Array, " K"] | None = None, **map_options) -> ModelComparison:
    """Which of the candidate `models` (e.g. a point force at each of several discs,
    `SpatialTendonRobot.point_load_candidates`) explains the measurements `zs` best:
    each candidate's static-load MAP and Laplace evidence (`static_load_map`, with
    `map_options`), and the posterior over the candidates under `prior` (default
    uniform). Candidates of one pytree structure (differing only in array fields) run
    as one vmapped program; others one after another. The candidates must share the
    measurement layout and the actuators."""
    models = list(models)
    if not models:
        raise ValueError("compare_models: give at least one candidate model")
    for k, m in enumerate(models):
        check_model(m, f"compare_models: models[{k}]")
        if m.measurement_space != models[0].measurement_space:
            raise ValueError(f"compare_models: models[{k}] measures something else than models[0] "
                             "(every candidate must explain the same measurements)")
    K = len(models)
    if prior is None:
        log_prior = jnp.full(K, -jnp.log(K))
    else:
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (K,) or np.any(prior < 0) or not np.isfinite(prior).all() or prior.sum() <= 0:
            raise ValueError(f"compare_models: prior must be K = {K} non-negative weights, got {prior.tolist()}")
        log_prior = jnp.log(jnp.asarray(prior / prior.sum()))

    arrays = [eqx.filter(m, eqx.is_array) for m in models]
    statics = [eqx.filter(m, eqx.is_array, inverse=True) for m in models]
    same = all(jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(arrays[0]) for a in arrays) and all(
        eqx.tree_equal(s, statics[0]) is True for s in statics)
    if same:  # one vmapped program over the candidates
        stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *arrays)
        estimates = _map_stacked(stacked, statics[0], zs, Q, map_options)
    else:
        each = [static_load_map(m, zs, Q, **map_options) for m in models]
        estimates = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *each)
    log_ev, posterior = _posterior(estimates, log_prior)
    return ModelComparison(log_ev, posterior, estimates)


@eqx.filter_jit
def _map_stacked(stacked, static, zs, Q, map_options):
    """Each candidate's static-load MAP, vmapped over the candidates' stacked arrays."""
    return jax.vmap(lambda a: static_load_map(eqx.combine(a, static), zs, Q, **map_options))(stacked)


@eqx.filter_jit
def _posterior(estimates, log_prior):
    usable = estimates.ok | (estimates.result == RESULTS.map_failed)
    log_ev = jnp.where(usable & jnp.isfinite(estimates.log_evidence), estimates.log_evidence, -jnp.inf)
    logits = log_ev + log_prior
    return log_ev, jnp.exp(logits - jax.scipy.special.logsumexp(logits))
