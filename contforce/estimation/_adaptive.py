r"""The change-point-adaptive window MAP (`AdaptiveWindowMAP`): the window filter of
`_window.py` with its window cut where a change-point test finds the load changed."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..core import RESULTS, with_finite_check
from ._base import (
    DIFF_JITTER,
    FilterStep,
    as_matrix,
    as_vector,
    chi2_threshold,
    information_inverse,
    mahalanobis,
    mask,
)
from ._window import (
    AbstractWindowMAP,
    AbstractWindowLinearization,
    ExactLinearization,
    LinearizationCache,
    _linearization,
    _problem,
    _push,
    _restart,
    _window_gauss_newton,
)


class AdaptiveWindowState(eqx.Module):
    zs: Float[Array, "K m"]
    taus: Float[Array, "K n"]
    valid: Bool[Array, " K"]
    F: Float[Array, " d"]
    length: Array  # the window length chosen at the last step
    cache: LinearizationCache | None = None


class AdaptiveWindowMAP(AbstractWindowMAP):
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

    `threshold` trades detection against false cuts. Its default (None) is
    `chi2_threshold(d)`, the value a Γ_h of an unchanged d-dimensional load exceeds with
    probability e⁻⁸ = 3.4·10⁻⁴: 16 for a 2-D force, 18.6 for a 3-D one (at 16 a 3-D
    force is cut falsely with probability 1.1·10⁻³).

    **Arguments:** `Q`; `max_window` (default 100, the paper's run length);
    `threshold` (default None: `chi2_threshold(d)`); `levels` (default 3); `P_F0`, `F0` as in
    `SlidingWindowMAP`; `iterations`, linearisations of the buffer per measurement
    (default 2: a Gauss–Newton step over the window, then the test);
    `linearization` (or the convenience `relinearize`) as in `SlidingWindowMAP`.
    """

    Q: Float[Array, "m m"]
    max_window: int = eqx.field(static=True, default=100)
    threshold: float | None = None
    levels: int = eqx.field(static=True, default=3)
    P_F0: Float[Array, "d d"] | float = 0.2**2
    F0: Float[Array, " d"] | float = 0.0
    iterations: int = eqx.field(static=True, default=2)
    linearization: AbstractWindowLinearization = ExactLinearization()

    def __init__(self, Q, max_window: int = 100, threshold: float | None = None, levels: int = 3, P_F0=0.2**2, F0=0.0,
                 iterations: int = 2, relinearize: int | None = None, *,
                 linearization: AbstractWindowLinearization | None = None):
        self.Q, self.max_window, self.threshold, self.levels = Q, max_window, threshold, levels
        self.P_F0, self.F0, self.iterations = P_F0, F0, iterations
        self.linearization = _linearization(relinearize, linearization)

    def __check_init__(self):
        if self.max_window < 1 or self.iterations < 1 or self.levels < 0:
            raise ValueError("AdaptiveWindowMAP: max_window and iterations must be >= 1, levels >= 0")
        self.linearization.check("AdaptiveWindowMAP", self.max_window)

    def init(self, model, z0):
        K, n = self.max_window, model.num_actuators
        return AdaptiveWindowState(jnp.zeros((K, z0.shape[0])), jnp.zeros((K, n)),
                                   jnp.zeros(K, dtype=bool), as_vector(self.F0, model.load_dim),
                                   jnp.array(0), self.linearization.empty_cache(model, K))

    def step(self, model, state, z):
        K, d = self.max_window, model.load_dim
        P_F0, F0 = as_matrix(self.P_F0, d), as_vector(self.F0, d)
        zs, taus, valid, cache = _push(model, state, z)
        age = jnp.arange(K)[::-1]  # 0 for the newest measurement
        w_all = valid.astype(float)
        w = (valid & (age <= state.length)).astype(float)  # last step's window, grown by one
        problem = _problem(model, zs, valid, w, self.Q, P_F0, F0)
        prior_info = problem.prior_info
        F, taus, result, terms, _, cache = _window_gauss_newton(problem, self.linearization, taus, state.F, cache,
                                                                self.iterations, update_last=False)
        # Every window's estimate, h = 1…K (clipped to the steps seen so far).
        lengths = jnp.minimum(jnp.arange(1, K + 1), jnp.sum(valid))
        Lam_suffix = jnp.cumsum(terms.Lam[::-1] * w_all[::-1, None, None], axis=0)[lengths - 1]
        beta_suffix = jnp.cumsum(terms.beta[::-1] * w_all[::-1, None], axis=0)[lengths - 1]
        P_h = information_inverse(Lam_suffix + prior_info[None])
        F_h = F[None] + jnp.einsum("hij,hj->hi", P_h, beta_suffix - (prior_info @ (F - F0))[None])
        # Change-point tests, binary segmentation from the whole buffer.
        j = jnp.array(K - 1)
        threshold = chi2_threshold(d) if self.threshold is None else self.threshold
        for _ in range(self.levels):
            stat = mahalanobis(P_h - P_h[j][None] + DIFF_JITTER * jnp.eye(d)[None], F_h - F_h[j][None])
            stat = jnp.where(lengths < lengths[j], stat, 0.0)
            best = jnp.argmax(stat)
            j = jnp.where(stat[best] > threshold, best, j)
        F_new, cov = F_h[j], P_h[j]
        taus_new = taus + (terms.g - jnp.einsum("kia,a->ki", terms.G, F_new - F)) * w_all[:, None]
        result = with_finite_check(result, F_new, cov, taus_new)
        ok = result == RESULTS.successful
        new = AdaptiveWindowState(zs, taus_new, valid, F_new, lengths[j], cache)
        restart = _restart(model, zs, valid, z, F0, cache)
        restart = AdaptiveWindowState(restart.zs, restart.taus, valid, restart.F, jnp.array(0), restart.cache)
        new = mask(ok, new, restart)
        return new, FilterStep(new.F, jnp.where(ok, cov, jnp.nan), result)
