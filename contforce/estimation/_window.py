r"""Window MAP filters: the force that best explains a window of measurements,
assuming it constant there (each step's τ_t an unknown, eliminated by its Schur
complement), with a fixed or a change-point-adaptive window."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from .._linalg import psd_solve
from .._results import RESULTS, first_failure, with_finite_check
from ._base import (
    DIFF_JITTER,
    AbstractForceFilter,
    FilterStep,
    as_matrix,
    as_vector,
    information_inverse,
    mahalanobis,
    mask,
)


class WindowState(eqx.Module):
    zs: Float[Array, "K m"]  # ring buffer of the last K measurements
    taus: Float[Array, "K n"]  # the current estimates of each buffered step's τ_t
    valid: Bool[Array, " K"]
    F: Float[Array, " d"]


class SlidingWindowMAP(AbstractForceFilter):
    r"""Sliding-window MAP: the force that best explains the last `window`
    measurements, assuming it is constant over the window, with each step's τ_t an
    unknown that is also measured (the factor-graph formulation of current work):

    $$(\hat F, \hat\tau_t) = \arg\min \sum_{t \in \text{window}}
       \big\|z_t \ominus [g(\tau_t, F); \tau_t]\big\|^2_{Q^{-1}}
       + \|F - F_0\|^2_{P_{F,0}^{-1}} .$$

    Solved by `iterations` Gauss–Newton steps per measurement, warm-started at the
    previous estimates. Each step's residual is linearised with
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
    """

    Q: Float[Array, "m m"]
    window: int = eqx.field(static=True, default=50)
    P_F0: Float[Array, "d d"] | float = 0.2**2
    F0: Float[Array, " d"] | float = 0.0
    iterations: int = eqx.field(static=True, default=2)

    def __check_init__(self):
        if self.window < 1 or self.iterations < 1:
            raise ValueError(
                f"SlidingWindowMAP: window and iterations must be >= 1, got {self.window}, {self.iterations}")

    def init(self, model, z0):
        K, n = self.window, model.num_actuators
        return WindowState(
            jnp.zeros((K, z0.shape[0])),
            jnp.zeros((K, n)),
            jnp.zeros(K, dtype=bool),
            as_vector(self.F0, model.load_dim),
        )

    def step(self, model, state, z):
        d = model.load_dim
        zs, taus, valid = _push(model, state, z)
        w = valid.astype(float)
        F, taus, result, _, S = _window_gauss_newton(
            model, zs, taus, state.F, valid, w, self.Q, as_matrix(self.P_F0, d), as_vector(self.F0, d),
            self.iterations, update_last=True)
        cov = information_inverse(S)
        result = with_finite_check(result, F, cov)
        ok = result == RESULTS.successful
        new = mask(ok, WindowState(zs, taus, valid, F), _restart(model, zs, valid, z, as_vector(self.F0, d)))
        return new, FilterStep(new.F, jnp.where(ok, cov, jnp.nan), result)


def _window_gauss_newton(model, zs, taus, F, valid, w, Q, P_F0, F0, iterations, *, update_last):
    """`iterations` Gauss–Newton linearisations of a window's MAP problem (each τ_t
    eliminated by its Schur complement), in one `lax.scan` (one traced linearisation of
    the buffer). The window's steps are weighted by `w` (1 inside, 0 outside); every
    valid step's τ_t follows the force update. With `update_last=False` the last
    linearisation only evaluates (the adaptive window tests at it).

    Returns `(F, taus, result, terms, S)`: the estimates, the status of the model
    solves and updates (a `RESULTS`), and the last linearisation's terms and information S."""
    w_all = valid.astype(float)
    Q_inv = psd_solve(Q, jnp.eye(Q.shape[0]))
    prior_info = psd_solve(P_F0, jnp.eye(P_F0.shape[0]))

    def iteration(carry, i):
        F, taus, result = carry
        terms = _window_terms(model, zs, taus, F, valid, Q_inv)
        S = jnp.sum(terms.Lam * w[:, None, None], axis=0) + prior_info
        b = jnp.sum(terms.beta * w[:, None], axis=0)
        dF = psd_solve(S, b - prior_info @ (F - F0))
        dtau = terms.g - jnp.einsum("kia,a->ki", terms.G, dF)
        update = (i < iterations - 1) | update_last
        step_result = terms.result
        step_result = RESULTS.where(update, with_finite_check(step_result, dF, dtau, S), step_result)
        result = RESULTS.where(result == RESULTS.successful, step_result, result)
        take = (result == RESULTS.successful) & update
        F = jnp.where(take, F + dF, F)
        taus = jnp.where(take, taus + dtau * w_all[:, None], taus)
        return (F, taus, result), (terms, S)

    init = (F, taus, RESULTS.successful)
    (F, taus, result), (terms, S) = jax.lax.scan(iteration, init, jnp.arange(iterations))
    last = jax.tree_util.tree_map(lambda a: a[-1], (terms, S))
    return F, taus, result, *last


class _WindowTerms(eqx.Module):
    Lam: Array  # (K, d, d) each step's information on F, its τ_t eliminated
    beta: Array  # (K, d) each step's reduced gradient b_F − I_Fτ I_ττ⁻¹ b_τ
    G: Array  # (K, n, d) I_ττ⁻¹ I_τF
    g: Array  # (K, n) I_ττ⁻¹ b_τ
    result: RESULTS  # successful if every valid step's model solve succeeded


def _push(model, state, z):
    """Append measurement z to the ring buffer; the new step's τ starts at its
    measurement (and so do the padding entries)."""
    _, z_tau = model.split_measurement(z)
    zs = jnp.concatenate([state.zs[1:], z[None]])
    valid = jnp.concatenate([state.valid[1:], jnp.array([True])])
    taus = jnp.concatenate([state.taus[1:], z_tau[None]])
    taus = jnp.where(valid[:, None], taus, z_tau)
    return zs, taus, valid


def _restart(model, zs, valid, z, F0):
    z_taus = jax.vmap(lambda y: model.split_measurement(y)[1])(zs)
    return WindowState(zs, jnp.where(valid[:, None], z_taus, model.split_measurement(z)[1]), valid, F0)


def _window_terms(model, zs, taus, F, valid, Q_inv) -> _WindowTerms:
    """One Gauss–Newton linearisation of every buffered step at (τ_t, F): the
    per-step Schur-complement terms of the block-arrow normal equations."""
    n = model.num_actuators
    w = valid.astype(float)
    lin = jax.vmap(lambda t: model.linearize(t, F))(taus)
    A = jax.vmap(model.measurement_jacobian)(lin.J, lin.C)  # (K, m, n+d)
    h = jax.vmap(model.measurement)(lin.value, taus)
    r = jax.vmap(model.residual)(zs, h)  # (K, m)
    r = jnp.where(valid[:, None], r, 0.0)  # the padding's residual may not exist (a zero quaternion)
    info = jnp.einsum("kai,ab,kbj->kij", A, Q_inv, A) * w[:, None, None]
    grad = jnp.einsum("kai,ab,kb->ki", A, Q_inv, r) * w[:, None]
    I_tt = info[:, :n, :n] + (1 - w)[:, None, None] * jnp.eye(n)  # padding: identity
    I_tF, I_FF = info[:, :n, n:], info[:, n:, n:]
    G = jax.vmap(psd_solve)(I_tt, I_tF)  # I_tt⁻¹ I_τF  (K, n, d)
    g = jax.vmap(psd_solve)(I_tt, grad[:, :n])  # I_tt⁻¹ b_τ  (K, n)
    Lam = I_FF - jnp.einsum("kia,kib->kab", I_tF, G)
    beta = grad[:, n:] - jnp.einsum("kia,ki->ka", I_tF, g)
    return _WindowTerms(Lam, beta, G, g, first_failure(lin.result, valid))


class AdaptiveWindowState(eqx.Module):
    zs: Float[Array, "K m"]
    taus: Float[Array, "K n"]
    valid: Bool[Array, " K"]
    F: Float[Array, " d"]
    length: Array  # the window length chosen at the last step


class AdaptiveWindowMAP(AbstractForceFilter):
    r"""The window MAP of `SlidingWindowMAP` with the window cut at every step where a
    change-point test finds the force changed: a force that has been static since
    the buffer began is estimated from all of it, one that has just changed from the
    measurements since the change. This is the filter that "knows a force can jump
    yet stops forgetting once it settles".

    The buffer holds the last `max_window` measurements. Gauss–Newton iterations (as
    in `SlidingWindowMAP`, each τ_t eliminated by its Schur complement) run over the
    window chosen at the previous step, grown by the new measurement. At the last
    linearisation $\bar F$, each buffered step's reduced information $\Lambda_t$
    and gradient $\beta_t$ give, for every length $h$, the Gauss–Newton estimate
    from the newest $h$ steps alone (suffix sums, one pass):

    $$S_h = P_{F,0}^{-1} + \sum_{\text{age}(t) < h} \Lambda_t,\qquad
      \hat F_h = \bar F + S_h^{-1}\Big(\sum_{\text{age}(t) < h}\beta_t
      - P_{F,0}^{-1}(\bar F - F_0)\Big),\qquad P_h = S_h^{-1}.$$

    For a window of length $w$, the generalised likelihood ratio statistic of "the
    force changed $h$ steps ago" against "it is constant over the window" is

    $$\Gamma_h = (\hat F_h - \hat F_w)^\top (P_h - P_w)^{-1} (\hat F_h - \hat F_w),$$

    the Mahalanobis distance of the two nested estimates by the covariance of their
    difference (equivalently, of the two disjoint segments' estimates): χ²₂ if the
    force did not change. If $\max_{h<w}\Gamma_h$ exceeds `threshold`, the window is
    cut to the maximising $h$ (the most likely change point) and the test is repeated
    inside it, `levels` times in all (binary segmentation: a ramp is a run of small
    changes). The step reports $\hat F_h$ and $P_h$ of the final window. The whole
    buffer is kept, so a false cut is undone at the next step.

    `threshold` trades detection against false cuts: each Γ_h of an unchanged force
    exceeds 16 (the default) with probability e⁻⁸ = 3.4·10⁻⁴.

    **Arguments:** `Q`; `max_window` (default 100, the paper's run length);
    `threshold` (default 16); `levels` (default 3); `P_F0`, `F0` as in
    `SlidingWindowMAP`; `iterations`, linearisations of the buffer per measurement
    (default 2: a Gauss–Newton step over the window, then the test).
    """

    Q: Float[Array, "m m"]
    max_window: int = eqx.field(static=True, default=100)
    threshold: float = 16.0
    levels: int = eqx.field(static=True, default=3)
    P_F0: Float[Array, "d d"] | float = 0.2**2
    F0: Float[Array, " d"] | float = 0.0
    iterations: int = eqx.field(static=True, default=2)

    def __check_init__(self):
        if self.max_window < 1 or self.iterations < 1 or self.levels < 0:
            raise ValueError("AdaptiveWindowMAP: max_window and iterations must be >= 1, levels >= 0")

    def init(self, model, z0):
        K, n = self.max_window, model.num_actuators
        return AdaptiveWindowState(jnp.zeros((K, z0.shape[0])), jnp.zeros((K, n)),
                                   jnp.zeros(K, dtype=bool), as_vector(self.F0, model.load_dim),
                                   jnp.array(0))

    def step(self, model, state, z):
        K, d = self.max_window, model.load_dim
        P_F0, F0 = as_matrix(self.P_F0, d), as_vector(self.F0, d)
        zs, taus, valid = _push(model, state, z)
        age = jnp.arange(K)[::-1]  # 0 for the newest measurement
        w_all = valid.astype(float)
        w = (valid & (age <= state.length)).astype(float)  # last step's window, grown by one
        prior_info = psd_solve(P_F0, jnp.eye(d))
        F, taus, result, terms, _ = _window_gauss_newton(
            model, zs, taus, state.F, valid, w, self.Q, P_F0, F0, self.iterations, update_last=False)
        # Every window's estimate, h = 1…K (clipped to the steps seen so far).
        lengths = jnp.minimum(jnp.arange(1, K + 1), jnp.sum(valid))
        Lam_suffix = jnp.cumsum(terms.Lam[::-1] * w_all[::-1, None, None], axis=0)[lengths - 1]
        beta_suffix = jnp.cumsum(terms.beta[::-1] * w_all[::-1, None], axis=0)[lengths - 1]
        P_h = information_inverse(Lam_suffix + prior_info)
        F_h = F + jnp.einsum("hij,hj->hi", P_h, beta_suffix - prior_info @ (F - F0))
        # Change-point tests, binary segmentation from the whole buffer.
        j = jnp.array(K - 1)
        for _ in range(self.levels):
            stat = mahalanobis(P_h - P_h[j] + DIFF_JITTER * jnp.eye(d), F_h - F_h[j])
            stat = jnp.where(lengths < lengths[j], stat, 0.0)
            best = jnp.argmax(stat)
            j = jnp.where(stat[best] > self.threshold, best, j)
        F_new, cov = F_h[j], P_h[j]
        taus_new = taus + (terms.g - jnp.einsum("kia,a->ki", terms.G, F_new - F)) * w_all[:, None]
        result = with_finite_check(result, F_new, cov, taus_new)
        ok = result == RESULTS.successful
        new = AdaptiveWindowState(zs, taus_new, valid, F_new, lengths[j])
        restart = _restart(model, zs, valid, z, F0)
        restart = AdaptiveWindowState(restart.zs, restart.taus, valid, restart.F, jnp.array(0))
        new = mask(ok, new, restart)
        return new, FilterStep(new.F, jnp.where(ok, cov, jnp.nan), result)
