r"""Window MAP filters: the force that best explains a window of measurements,
assuming it constant there (each step's τ_t an unknown, eliminated by its Schur
complement): the sliding window and the pieces the change-point-adaptive one
(`_adaptive.py`) shares."""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..core import psd_solve, symmetrize
from ..core import RESULTS, first_failure, with_finite_check
from ._base import (
    AbstractForceFilter,
    FilterStep,
    as_matrix,
    as_vector,
    information_inverse,
    mask,
)


class LinearizationCache(eqx.Module):
    """Each buffered step's stored linearisation (`relinearize=k`): the point
    x = [τ, F] it was taken at, the residual z ⊖ h(x) there and the tangent Jacobian
    A = [[J, C], [I, 0]], and whether it succeeded."""

    x: Float[Array, "K k"]
    r: Float[Array, "K mt"]
    A: Float[Array, "K mt k"]
    ok: Bool[Array, " K"]


class WindowState(eqx.Module):
    zs: Float[Array, "K m"]  # ring buffer of the last K measurements
    taus: Float[Array, "K n"]  # the current estimates of each buffered step's τ_t
    valid: Bool[Array, " K"]
    F: Float[Array, " d"]
    cache: LinearizationCache | None = None


class _WindowProblem(eqx.Module):
    """The data of one window's MAP problem: the buffered measurements `zs` and which
    are `valid`, the window's weights `w` (1 inside, 0 outside), the inverse
    measurement covariance and the load prior's information and mean."""

    model: object
    zs: Float[Array, "K m"]
    valid: Bool[Array, " K"]
    w: Float[Array, " K"]
    Q_inv: Float[Array, "mt mt"]
    prior_info: Float[Array, "d d"]
    F0: Float[Array, " d"]


class AbstractWindowLinearization(eqx.Module):
    """How a window filter linearises its window at each Gauss–Newton iteration (a
    strategy)."""

    @abc.abstractmethod
    def empty_cache(self, model, K: int):
        """The stored linearisations of an empty buffer of K steps (None if none are
        stored)."""

    @abc.abstractmethod
    def terms(self, problem: _WindowProblem, taus, F, cache):
        """The window's Schur-complement terms at `(taus, F)`: `(terms, weights,
        cache)`, the weights being the window's, less any step without a usable
        linearisation."""

    @abc.abstractmethod
    def check(self, name: str, K: int) -> None:
        """Raise a `ValueError` naming `name` if the strategy does not fit a window of
        K steps."""


class ExactLinearization(AbstractWindowLinearization):
    """Every iteration linearises every buffered step at the current estimates (exact
    Gauss–Newton: `window × iterations` model linearisations per measurement)."""

    def empty_cache(self, model, K):
        return None

    def check(self, name, K):
        pass

    def terms(self, problem, taus, F, cache):
        return _window_terms(problem.model, problem.zs, taus, F, problem.valid, problem.Q_inv), problem.w, cache


class StoredLinearization(AbstractWindowLinearization):
    r"""Each buffered step keeps the linearisation it was last given and enters as its
    first-order model about that point, $r_t \approx (z_t \ominus h(\bar x_t)) -
    A_t (x_t - \bar x_t)$; each iteration linearises only the newest measurement and
    the `relinearize` = k steps of the window whose model has moved the most,
    $|A_t (x_t - \bar x_t)|^2_{Q^{-1}}$ (the relinearisation rule of incremental
    smoothers such as iSAM2): `(k + 1) × iterations` linearisations per measurement.
    It differs from the exact method by second-order terms in how far the estimate
    has moved since each step was linearised; with k = window − 1 it is the exact
    method. A step whose model solve failed (or, after a restart, every stored step)
    leaves the window until it is linearised again."""

    relinearize: int = eqx.field(static=True)

    def empty_cache(self, model, K):
        mt = model.measurement_space.dim
        k = model.num_actuators + model.load_dim
        return LinearizationCache(jnp.zeros((K, k)), jnp.zeros((K, mt)), jnp.zeros((K, mt, k)),
                                  jnp.zeros(K, dtype=bool))

    def terms(self, problem, taus, F, cache):
        p = problem
        cache, result = _relinearize(p.model, p.zs, taus, F, p.valid, p.w, cache, self.relinearize, p.Q_inv)
        terms = _cached_terms(p.model, taus, F, p.valid, cache, result, p.Q_inv)
        return terms, jnp.where(cache.ok, p.w, 0.0), cache

    def check(self, name, K):
        check_relinearize(name, self.relinearize, K)


def _linearization(relinearize, linearization) -> AbstractWindowLinearization:
    """The strategy of the `relinearize` convenience (None: exact; k: stored)."""
    if linearization is not None:
        if relinearize is not None:
            raise ValueError("give linearization or relinearize, not both")
        return linearization
    return ExactLinearization() if relinearize is None else StoredLinearization(int(relinearize))


class AbstractWindowMAP(AbstractForceFilter):
    """A window MAP filter (sliding or adaptive): what they share beyond the filter
    interface, the window's `linearization` strategy."""

    linearization: eqx.AbstractVar[AbstractWindowLinearization]

    @property
    def relinearize(self) -> int | None:
        """The stored linearisation's k (None for the exact one)."""
        return getattr(self.linearization, "relinearize", None)


class SlidingWindowMAP(AbstractWindowMAP):
    r"""Sliding-window MAP: the force that best explains the last `window`
    measurements, assuming it is constant over the window, with each step's τ_t an
    unknown that is also measured (the factor-graph formulation of current work):

    $$(\hat F, \hat\tau_t) = \arg\min \sum_{t \in \text{window}}
       \big\|z_t \ominus [g(\tau_t, F); \tau_t]\big\|^2_{Q^{-1}}
       + \|F - F_0\|^2_{P_{F,0}^{-1}} .$$

    Solved by `iterations` Gauss–Newton steps per measurement, warm-started at the
    previous estimates (`iterations` linearisations of the whole window per
    measurement; see `relinearize` for the fast variant). Each step's residual is
    linearised with
    $A_t = \begin{bmatrix} J_t & C_t \\ I & 0\end{bmatrix}$; the normal equations are
    block-arrow shaped, so each τ_t is eliminated by its Schur complement:

    $$S = \sum_t \big(\mathcal I^t_{FF} - \mathcal I^t_{F\tau}(\mathcal I^t_{\tau\tau})^{-1}
        \mathcal I^t_{\tau F}\big) + P_{F,0}^{-1},\qquad
      \delta F = S^{-1}\Big(\sum_t \big(b^t_F - \mathcal I^t_{F\tau}(\mathcal I^t_{\tau\tau})^{-1} b^t_\tau\big)
        - P_{F,0}^{-1}(F - F_0)\Big),$$
    $$\delta\tau_t = (\mathcal I^t_{\tau\tau})^{-1}(b^t_\tau - \mathcal I^t_{\tau F}\,\delta F),
      \qquad \mathcal I^t = A_t^\top Q^{-1} A_t,\quad b^t = A_t^\top Q^{-1} r_t ,$$

    and the reported covariance is $S^{-1}$ at the last linearisation (the
    marginal Laplace covariance of F). A long window approaches the Cramér–Rao bound
    of a static force; its length trades that against how long a changed force
    takes to leave the window (a window that spans a change is biased).

    The prior $P_{F,0}$ defaults to (0.2 N)² per axis, about the buckling load of the
    paper's robot (π²EI/4L² ≈ 0.18 N): weak inside the physical range, but it keeps a
    window that spans a force change from wandering to loads where the model has no
    solution. If a model solve fails, the step is counted as a failure and the
    estimate restarts from the prior mean.

    `linearization` chooses how the window is linearised: `ExactLinearization()`
    (the default) or `StoredLinearization(k)`, the fast variant for a slow robot
    model (the spatial rod); `relinearize=k` is a convenience for the latter.

    `consider` (default 0): the last `consider` components u of the load are
    *consider* parameters (`cf.calibration.ConsiderParameters`): held at their prior
    mean, never estimated, their prior covariance $\Sigma_u$ the corresponding block
    of `P_F0`. With $S$ split into the estimated load's and u's blocks, the estimate
    solves $S_{FF}$ alone and its covariance is the consider covariance
    $S_{FF}^{-1} + S_{FF}^{-1} S_{Fu} \Sigma_u S_{uF} S_{FF}^{-1}$ (the same u in
    every step of the window: its effect on the estimate, not independent noise), with
    the cross-covariance $-S_{FF}^{-1} S_{Fu}\Sigma_u$ and u's block $\Sigma_u$.
    """

    Q: Float[Array, "m m"]
    window: int = eqx.field(static=True, default=50)
    P_F0: Float[Array, "d d"] | float = 0.2**2
    F0: Float[Array, " d"] | float = 0.0
    iterations: int = eqx.field(static=True, default=2)
    linearization: AbstractWindowLinearization = ExactLinearization()
    consider: int = eqx.field(static=True, default=0)

    def __init__(self, Q, window: int = 50, P_F0=0.2**2, F0=0.0, iterations: int = 2,
                 relinearize: int | None = None, *, linearization: AbstractWindowLinearization | None = None,
                 consider: int = 0):
        self.Q, self.window, self.P_F0, self.F0, self.iterations = Q, window, P_F0, F0, iterations
        self.linearization = _linearization(relinearize, linearization)
        self.consider = int(consider)

    def __check_init__(self):
        if self.window < 1 or self.iterations < 1:
            raise ValueError(
                f"SlidingWindowMAP: window and iterations must be >= 1, got {self.window}, {self.iterations}")
        if self.consider < 0:
            raise ValueError(f"SlidingWindowMAP: consider must be >= 0, got {self.consider}")
        self.linearization.check("SlidingWindowMAP", self.window)

    def init(self, model, z0):
        K, n = self.window, model.num_actuators
        return WindowState(
            jnp.zeros((K, z0.shape[0])),
            jnp.zeros((K, n)),
            jnp.zeros(K, dtype=bool),
            as_vector(self.F0, model.load_dim),
            self.linearization.empty_cache(model, K),
        )

    def step(self, model, state, z):
        d = model.load_dim
        zs, taus, valid, cache = _push(model, state, z)
        problem = _problem(model, zs, valid, valid.astype(float), self.Q, as_matrix(self.P_F0, d),
                           as_vector(self.F0, d))
        F, taus, result, _, S, cache = _window_gauss_newton(problem, self.linearization, taus, state.F, cache,
                                                            self.iterations, update_last=True,
                                                            consider=self.consider)
        cov = information_inverse(S) if not self.consider else consider_covariance(
            S, problem.prior_info, as_matrix(self.P_F0, d), self.consider)
        result = with_finite_check(result, F, cov)
        ok = result == RESULTS.successful
        restart = _restart(model, zs, valid, z, as_vector(self.F0, d), cache)
        new = mask(ok, WindowState(zs, taus, valid, F, cache), restart)
        return new, FilterStep(new.F, jnp.where(ok, cov, jnp.nan), result)


def check_relinearize(name, k, K):
    """`relinearize` is None or in [0, K − 1] for a window of K steps (a `ValueError`
    naming `name` otherwise; the config layer raises it as a `ConfigError`)."""
    if k is not None and not 0 <= k <= K - 1:
        raise ValueError(f"{name}: relinearize must be None or an integer in [0, {K - 1}] "
                         f"(the window less its newest step), got {k}")


def _problem(model, zs, valid, w, Q, P_F0, F0) -> _WindowProblem:
    Q_inv = psd_solve(Q, jnp.eye(Q.shape[0]))
    prior_info = psd_solve(P_F0, jnp.eye(P_F0.shape[0]))
    return _WindowProblem(model, zs, valid, w, Q_inv, prior_info, F0)


def consider_covariance(S, prior_info, P_F0, c: int):
    """The covariance of [F; u] when the last `c` load components u are considered
    (see `SlidingWindowMAP`): `S` the window's information with the prior
    `prior_info` in it, `P_F0` the prior covariance (its u block Σ_u)."""
    k = S.shape[0] - c
    data = S - prior_info  # the measurements' information alone (the prior is block-diagonal)
    S_FF = S[:k, :k]
    S_Fu = data[:k, k:]
    Sigma_u = P_F0[k:, k:]
    inv = information_inverse(S_FF)
    gain = inv @ S_Fu  # how the estimate moves with u
    P_FF = symmetrize(inv + gain @ Sigma_u @ gain.T)
    P_Fu = -gain @ Sigma_u
    return jnp.block([[P_FF, P_Fu], [P_Fu.T, Sigma_u]])


def _window_gauss_newton(problem: _WindowProblem, linearization: AbstractWindowLinearization, taus, F, cache,
                         iterations: int, *, update_last: bool, consider: int = 0):
    """`iterations` Gauss–Newton linearisations of a window's MAP problem (each τ_t
    eliminated by its Schur complement), in one `lax.scan` (one traced linearisation of
    the buffer), linearised as `linearization` says. Every valid step's τ_t follows
    the force update. With `update_last=False` the last linearisation only evaluates
    (the adaptive window tests at it).

    Returns `(F, taus, result, terms, S, cache)`: the estimates, the status of the
    model solves and updates (a `RESULTS`), the last linearisation's terms and
    information S, and the updated cache. The last `consider` load components are
    held (their rows of the update zero, the rest solved on the estimated block)."""
    w_all = problem.valid.astype(float)
    k = F.shape[0] - consider

    def iteration(carry, i):
        F, taus, result, cache = carry
        terms, w_i, cache = linearization.terms(problem, taus, F, cache)
        S = jnp.sum(terms.Lam * w_i[:, None, None], axis=0) + problem.prior_info
        b = jnp.sum(terms.beta * w_i[:, None], axis=0)
        rhs = b - problem.prior_info @ (F - problem.F0)
        if consider:
            dF = jnp.concatenate([psd_solve(S[:k, :k], rhs[:k]), jnp.zeros(consider, rhs.dtype)])
        else:
            dF = psd_solve(S, rhs)
        dtau = terms.g - jnp.einsum("kia,a->ki", terms.G, dF)
        update = (i < iterations - 1) | update_last
        step_result = terms.result
        step_result = RESULTS.where(update, with_finite_check(step_result, dF, dtau, S), step_result)
        result = RESULTS.where(result == RESULTS.successful, step_result, result)
        take = (result == RESULTS.successful) & update
        F = jnp.where(take, F + dF, F)
        taus = jnp.where(take, taus + dtau * w_all[:, None], taus)
        return (F, taus, result, cache), (terms, S)

    init = (F, taus, RESULTS.successful, cache)
    (F, taus, result, cache), (terms, S) = jax.lax.scan(iteration, init, jnp.arange(iterations))
    last = jax.tree_util.tree_map(lambda a: a[-1], (terms, S))
    return F, taus, result, *last, cache


class _WindowTerms(eqx.Module):
    Lam: Array  # (K, d, d) each step's information on F, its τ_t eliminated
    beta: Array  # (K, d) each step's reduced gradient b_F − I_Fτ I_ττ⁻¹ b_τ
    G: Array  # (K, n, d) I_ττ⁻¹ I_τF
    g: Array  # (K, n) I_ττ⁻¹ b_τ
    result: RESULTS  # successful if every valid step's model solve succeeded


def _shift(buffer, new):
    return jnp.concatenate([buffer[1:], new[None]])


def _push(model, state, z):
    """Append measurement z to the ring buffer; the new step's τ starts at its
    measurement (and so do the padding entries). A cache moves with it (the new
    step not yet linearised)."""
    _, z_tau = model.split_measurement(z)
    zs = _shift(state.zs, z)
    valid = _shift(state.valid, jnp.array(True))
    taus = _shift(state.taus, z_tau)
    taus = jnp.where(valid[:, None], taus, z_tau)
    cache = state.cache
    if cache is not None:
        cache = LinearizationCache(
            _shift(cache.x, jnp.zeros_like(cache.x[0])), _shift(cache.r, jnp.zeros_like(cache.r[0])),
            _shift(cache.A, jnp.zeros_like(cache.A[0])), _shift(cache.ok, jnp.array(False)))
    return zs, taus, valid, cache


def _restart(model, zs, valid, z, F0, cache=None):
    """The state after a failed step: the prior mean, every τ_t at its measurement,
    and no stored linearisation usable (each re-enters when it is linearised again)."""
    z_taus = jax.vmap(lambda y: model.split_measurement(y)[1])(zs)
    if cache is not None:
        cache = eqx.tree_at(lambda c: c.ok, cache, jnp.zeros_like(cache.ok))
    return WindowState(zs, jnp.where(valid[:, None], z_taus, model.split_measurement(z)[1]), valid, F0, cache)


def _linearized_residuals(model, zs, taus, F, valid):
    """Each step's tangent Jacobian A = [[J, C], [I, 0]] and residual z ⊖ h at (τ_t, F)."""
    lin = jax.vmap(lambda t: model.linearize(t, F))(taus)
    A = jax.vmap(model.measurement_jacobian)(lin.J, lin.C)  # (K, m, n+d)
    h = jax.vmap(model.measurement)(lin.value, taus)
    r = jax.vmap(model.residual)(zs, h)  # (K, m)
    r = jnp.where(valid[:, None], r, 0.0)  # the padding's residual may not exist (a zero quaternion)
    return A, r, lin.result


def _window_terms(model, zs, taus, F, valid, Q_inv) -> _WindowTerms:
    """One Gauss–Newton linearisation of every buffered step at (τ_t, F): the
    per-step Schur-complement terms of the block-arrow normal equations."""
    A, r, result = _linearized_residuals(model, zs, taus, F, valid)
    return _terms(model, A, r, valid, result, Q_inv)


def _relinearize(model, zs, taus, F, valid, w, cache: LinearizationCache, k: int, Q_inv):
    """Linearise, at the current (τ_t, F), the newest step and the k steps of the window
    (`w` > 0) whose stored first-order models have moved the most since they were
    linearised (the whitened change of their prediction, |A_t (x_t − x̄_t)|²_{Q⁻¹}; a
    step without a usable one first), into the cache: k + 1 model linearisations, one
    vmap. Returns the cache and the result of those solves."""
    K = zs.shape[0]
    x = jnp.concatenate([taus, jnp.broadcast_to(F, (K, F.shape[0]))], axis=1)
    moved = jnp.einsum("kai,ki->ka", cache.A, x - cache.x)
    moved = jnp.einsum("ka,ab,kb->k", moved, Q_inv, moved)
    # The newest first (inf), then the steps without a usable model (the largest finite
    # number: after a restart every step of a sliding window ties there), then by movement.
    priority = jnp.where(cache.ok, moved, jnp.finfo(moved.dtype).max)
    priority = jnp.where(valid & (w > 0), priority, -1.0).at[K - 1].set(jnp.inf)
    _, idx = jax.lax.top_k(priority, k + 1)
    A, r, result = _linearized_residuals(model, zs[idx], taus[idx], F, valid[idx])
    ok = result == RESULTS.successful
    cache = LinearizationCache(cache.x.at[idx].set(x[idx]), cache.r.at[idx].set(r), cache.A.at[idx].set(A),
                               cache.ok.at[idx].set(ok & valid[idx]))
    return cache, first_failure(result, valid[idx])


def _cached_terms(model, taus, F, valid, cache: LinearizationCache, result, Q_inv) -> _WindowTerms:
    """The window's terms from the stored first-order models, r_t = r̄_t − A_t (x_t − x̄_t),
    with `result` that of the solves just made (a step without a usable stored
    linearisation weighs 0)."""
    x = jnp.concatenate([taus, jnp.broadcast_to(F, (taus.shape[0], F.shape[0]))], axis=1)
    usable = valid & cache.ok
    r = cache.r - jnp.einsum("kai,ki->ka", cache.A, x - cache.x)
    r = jnp.where(usable[:, None], r, 0.0)
    A = jnp.where(usable[:, None, None], cache.A, 0.0)
    return _terms(model, A, r, usable, result, Q_inv)


def _terms(model, A, r, valid, result, Q_inv) -> _WindowTerms:
    n = model.num_actuators
    w = valid.astype(float)
    info = jnp.einsum("kai,ab,kbj->kij", A, Q_inv, A) * w[:, None, None]
    grad = jnp.einsum("kai,ab,kb->ki", A, Q_inv, r) * w[:, None]
    I_tt = info[:, :n, :n] + (1 - w)[:, None, None] * jnp.eye(n)[None]  # padding: identity
    I_tF, I_FF = info[:, :n, n:], info[:, n:, n:]
    G = jax.vmap(psd_solve)(I_tt, I_tF)  # I_tt⁻¹ I_τF  (K, n, d)
    g = jax.vmap(psd_solve)(I_tt, grad[:, :n])  # I_tt⁻¹ b_τ  (K, n)
    Lam = I_FF - jnp.einsum("kia,kib->kab", I_tF, G)
    beta = grad[:, n:] - jnp.einsum("kia,ki->ka", I_tF, g)
    return _WindowTerms(Lam, beta, G, g, first_failure(result, valid))
