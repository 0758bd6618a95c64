r"""Recursive Gaussian filters on a random walk of $x = [\tau, F]$: the EKF (with a
jump test), the iterated EKF and the unscented Kalman filter."""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..core import psd_solve, symmetrize
from ..core import RESULTS, first_failure, with_finite_check
from ._base import (
    DIFF_JITTER,
    AbstractForceFilter,
    FilterStep,
    as_matrix,
    as_vector,
    chi2_threshold,
    information_inverse,
    joseph_update,
    linearized_measurement,
    mahalanobis,
    mask,
)


class JumpStatistics(eqx.Module):
    """The Willsky–Jones statistics of a `JumpTest`'s candidate jump times."""

    E: Float[Array, "M k d"]  # how a unit force jump at each candidate time enters the error
    d: Float[Array, "M d"]  # Σ Gᵀ S⁻¹ ν since each candidate time
    C: Float[Array, "M d d"]  # Σ Gᵀ S⁻¹ G
    active: Bool[Array, " M"]


class GaussianState(eqx.Module):
    """Mean `x = [τ (n), F (d)]` and covariance `P` of a recursive filter, and the
    statistics of its jump test (None without one)."""

    x: Float[Array, " k"]
    P: Float[Array, "k k"]
    started: Bool[Array, ""]
    jump: JumpStatistics | None = None


class _RandomWalkFilter(AbstractForceFilter):
    r"""The recursive filters' shared model: a random walk on x = [τ, F].

    Prediction: $x^- = x$, $P^- = P + W$, $W = \mathrm{blkdiag}(W_\tau, W_F)$. At the
    first step the prior on τ is centred on the first τ measurement with covariance
    `tau0_scale`·Q_ττ (weak; it only fixes the linearisation point) and the force prior
    is $N(F_0, P_{F,0})$.

    **Arguments** (shared by `RecursiveEKF`, `IteratedEKF`, `UnscentedKF`): `Q` the
    measurement covariance (tangent space); `W_tau` (n, n) and `W_F` (d, d), the
    process noise per step (SI; `W_F` may also be a variance per axis, and zero);
    `P_F0` the initial force covariance, (d, d) or a variance per axis (default
    (50 mN)² per axis: the paper's forces, up to 100 mN per axis, lie within 2σ, where
    the paper's Σ_F = (10 mN)² is far too confident for test 2; much wider priors put
    the UKF's sigma points past the robot's buckling load, ≈ 0.18 N, where the model
    has no solution); `F0` the initial force (default 0); `tau0_scale`; `consider`
    (default 0): the last `consider` components of the load are *consider* states
    (the Schmidt–Kalman filter, `cf.calibration.ConsiderParameters`): never updated,
    their cross-covariance with the others carried.
    """

    Q: Float[Array, "m m"]
    W_tau: Float[Array, "n n"]
    W_F: Float[Array, "d d"] | float
    P_F0: Float[Array, "d d"] | float = 0.05**2
    F0: Float[Array, " d"] | float = 0.0
    tau0_scale: float = 100.0
    consider: int = 0

    def _updated(self, k: int):
        """Which of the k states an update changes (all but the consider states)."""
        return jnp.arange(k) < k - self.consider

    def _prior(self, model) -> GaussianState:
        """The state before the first measurement (the force prior)."""
        n, d = model.num_actuators, model.load_dim
        x = jnp.concatenate([jnp.zeros(n), as_vector(self.F0, d)])
        P = jnp.zeros((n + d, n + d)).at[n:, n:].set(as_matrix(self.P_F0, d))
        return GaussianState(x, P, jnp.array(False))

    def _predict(self, model, state, z):
        n, d = model.num_actuators, model.load_dim
        _, z_tau = model.split_measurement(z)
        x = jnp.where(state.started, state.x, state.x.at[:n].set(z_tau))
        W = jnp.zeros_like(state.P).at[:n, :n].set(self.W_tau).at[n:, n:].set(as_matrix(self.W_F, d))
        P_start = state.P.at[:n, :n].set(self.tau0_scale * model.actuator_block(self.Q))
        P = jnp.where(state.started, state.P + W, P_start)
        return x, P

    def _finish(self, model, state, new, result):
        """The step's outcome: `new` if it succeeded; if the model solve failed (the
        state is where the model has no solution, e.g. an estimate overshooting past the
        buckling load), a restart from the prior (τ from the next measurement), so that
        one bad step does not fail every later one; if only the update is not finite
        (a bad measurement), the previous state."""
        n = model.num_actuators
        solve_failed = result != RESULTS.successful
        result = with_finite_check(result, new.x, new.P)
        ok = result == RESULTS.successful
        restart = self.init(model, None)  # the prior (and a fresh jump test)
        new = mask(ok, new, mask(solve_failed, restart, state))
        return new, FilterStep(new.x[n:], jnp.where(ok, new.P[n:, n:], jnp.nan), result)


class JumpTest(eqx.Module):
    r"""The generalised likelihood ratio test of Willsky & Jones (1976) for a jump ν
    in F at any of the last `window` steps θ (a strategy of `RecursiveEKF`).

    A jump at θ enters the prior error at θ as $E_\theta = [0; I]\,\nu$, propagates
    as $E \leftarrow (I - KH)E$ and shows in the innovations as $G = HE$; with
    $d_\theta = \sum G^\top S^{-1}\nu_t$ and $C_\theta = \sum G^\top S^{-1}G$ over the
    steps since θ, the statistic $\ell_\theta = d_\theta^\top C_\theta^{-1}d_\theta$ is
    χ²_d under no jump. When $\max_\theta \ell_\theta$ exceeds `threshold`, the
    estimate is corrected by the jump's MAP under the prior $N(0, P_{F,0})$,
    $\hat\nu = (C_\theta + P_{F,0}^{-1})^{-1}d_\theta$ (which keeps a poorly observed
    direction's correction in the physical range): $x \leftarrow x + E_\theta\hat\nu$,
    $P \leftarrow P + E_\theta (C_\theta + P_{F,0}^{-1})^{-1}E_\theta^\top$, and the
    statistics restart.

    **Arguments:** `window` (M ≥ 1, candidate jump times); `threshold` (default None:
    `chi2_threshold(d)` for the d jumping components, the χ²_d value exceeded with
    probability e⁻⁸ = 3.4·10⁻⁴ per candidate under no jump; 16 for a 2-D force);
    `components` (default None: every load component): the first `components` of the load may jump, the rest (an
    `UncertainModel`'s parameters) may not.
    """

    window: int = eqx.field(static=True)
    threshold: float | None = None
    components: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.window < 1:
            raise ValueError(f"JumpTest: window must be >= 1, got {self.window}")

    def init(self, k: int, d: int) -> JumpStatistics:
        M = self.window
        return JumpStatistics(jnp.zeros((M, k, d)), jnp.zeros((M, d)), jnp.zeros((M, d, d)),
                              jnp.zeros(M, dtype=bool))

    def correct(self, stats: JumpStatistics, started, x, P, H, S, K, nu, n: int, P_F0):
        """Add this step's innovation to every candidate's statistics and, if the test
        fires, correct `(x, P)` by the most likely jump: `(x, P, statistics)`. `P_F0`
        is the load's prior (its block of the jumping components is used)."""
        d = P_F0.shape[0] if self.components is None else self.components
        P_F0 = P_F0[:d, :d]
        k = x.shape[0]
        eye_d = jnp.eye(d)
        # A new candidate: a jump just before this measurement (not at the first step).
        E0 = jnp.zeros((k, d)).at[n:n + d].set(eye_d)
        E = jnp.concatenate([stats.E[1:], E0[None]])
        dsum = jnp.concatenate([stats.d[1:], jnp.zeros((1, d))])
        Cm = jnp.concatenate([stats.C[1:], jnp.zeros((1, d, d))])
        active = jnp.concatenate([stats.active[1:], started[None]])
        G = jnp.einsum("ij,mjk->mik", H, E)  # (M, m, d)
        SiG = jax.vmap(lambda g: psd_solve(S, g))(G)
        dsum = dsum + jnp.einsum("mik,i->mk", SiG, nu)
        Cm = Cm + jnp.einsum("mik,mil->mkl", G, SiG)
        E = jnp.einsum("ij,mjk->mik", jnp.eye(k) - K @ H, E)
        Cm_safe = jnp.where(active[:, None, None], Cm, eye_d[None]) + DIFF_JITTER * eye_d[None]
        stat = jnp.where(active, mahalanobis(Cm_safe, dsum), 0.0)
        best = jnp.argmax(stat)
        threshold = chi2_threshold(d) if self.threshold is None else self.threshold
        jump = stat[best] > threshold
        Cinv = information_inverse(Cm_safe[best] + information_inverse(P_F0))
        jump_mean = Cinv @ dsum[best]
        x = jnp.where(jump, x + E[best] @ jump_mean, x)
        P = jnp.where(jump, symmetrize(P + E[best] @ Cinv @ E[best].T), P)
        keep = ~jump
        return x, P, JumpStatistics(E, jnp.where(keep, dsum, 0.0), jnp.where(keep, Cm, 0.0), active & keep)


class RecursiveEKF(_RandomWalkFilter):
    r"""A recursive EKF with a random-walk model of τ and F and the covariance
    carried across steps; τ is a state measured once per step.

    $$h(x) = [g(\tau, F); \tau],\qquad H = \begin{bmatrix} J & C \\ I & 0\end{bmatrix}
      \text{ at } x^-,\qquad S = HP^-H^\top + Q,\quad K = P^-H^\top S^{-1}$$
    $$x = x^- + K(z \ominus h(x^-)),\qquad P = (I-KH)P^-(I-KH)^\top + KQK^\top$$

    **Force jumps:** with a `jump_test` (a `JumpTest`), a force that jumps is
    followed even with `W_F` zero (a force that settles is then no longer forgotten).

    **Arguments:** those of the random-walk model (`Q`, `W_tau`, `W_F`, `P_F0`, `F0`,
    `tau0_scale`; see `_RandomWalkFilter`); `jump_test` (default None: no test). As
    a convenience, `jump_window=M` (> 0) and `jump_threshold` make
    `JumpTest(M, jump_threshold)`.
    """

    jump_test: JumpTest | None

    def __init__(self, Q, W_tau, W_F, P_F0=0.05**2, F0=0.0, tau0_scale=100.0, jump_window: int = 0,
                 jump_threshold: float | None = None, *, jump_test: JumpTest | None = None, consider: int = 0):
        self.Q, self.W_tau, self.W_F, self.P_F0, self.F0, self.tau0_scale = Q, W_tau, W_F, P_F0, F0, tau0_scale
        self.consider = consider
        if jump_test is not None and jump_window:
            raise ValueError("RecursiveEKF: give jump_test, or jump_window and jump_threshold, not both")
        if jump_test is None and jump_window:
            jump_test = JumpTest(int(jump_window)) if jump_threshold is None else JumpTest(int(jump_window),
                                                                                            jump_threshold)
        self.jump_test = jump_test

    @property
    def jump_window(self) -> int:
        """The jump test's window (0 without a test)."""
        return 0 if self.jump_test is None else self.jump_test.window

    def init(self, model, z0):
        state = self._prior(model)
        if self.jump_test is None:
            return state
        d = model.load_dim if self.jump_test.components is None else self.jump_test.components
        return GaussianState(state.x, state.P, state.started, self.jump_test.init(state.x.shape[0], d))

    def step(self, model, state, z):
        x_prior, P_prior = self._predict(model, state, z)
        h, H, result = linearized_measurement(model, x_prior)
        nu = model.residual(z, h)
        x, P, S, K = joseph_update(x_prior, P_prior, H, nu, self.Q, self._updated(x_prior.shape[0]))
        jump = None
        if self.jump_test is not None:
            x, P, jump = self.jump_test.correct(state.jump, state.started, x, P, H, S, K, nu,
                                                model.num_actuators, as_matrix(self.P_F0, model.load_dim))
        return self._finish(model, state, GaussianState(x, P, jnp.array(True), jump), result)


class AbstractLineSearch(eqx.Module):
    """How `IteratedEKF` takes a Gauss–Newton step (a strategy)."""

    @abc.abstractmethod
    def choose(self, cost, x_i, x_next, cost_i, ok_i, first):
        """From the iterate `x_i` (MAP cost `cost_i`) and the Gauss–Newton point
        `x_next` (its linearisation succeeded: `ok_i`), the next iterate: `(x, its
        cost, whether the step was taken)`. `cost(x)` evaluates the step's MAP cost
        (inf where the model has no solution); `first` marks the first iteration,
        the EKF update, which is always taken."""


class FullStep(AbstractLineSearch):
    """The undamped Gauss–Newton step, taken whenever its linearisation succeeded (no
    cost is evaluated)."""

    def choose(self, cost, x_i, x_next, cost_i, ok_i, first):
        take = first | ok_i
        return jnp.where(take, x_next, x_i), cost_i, take


class BacktrackingLineSearch(AbstractLineSearch):
    """Of the step `fractions` (largest last), the largest that lowers the MAP cost,
    none if none does (one model solve per fraction, vmapped)."""

    fractions: tuple[float, ...] = eqx.field(static=True, default=(0.125, 0.25, 0.5, 1.0))

    def __check_init__(self):
        if not self.fractions or self.fractions[-1] != 1.0 or list(self.fractions) != sorted(self.fractions):
            raise ValueError(f"BacktrackingLineSearch: fractions must increase to 1.0, got {self.fractions}")

    def choose(self, cost, x_i, x_next, cost_i, ok_i, first):
        alphas = jnp.asarray(self.fractions)
        cands = x_i[None] + alphas[:, None] * (x_next - x_i)[None]
        costs = jax.vmap(cost)(cands)
        better = ok_i & (costs < cost_i)
        last = len(self.fractions) - 1 - jnp.argmax(better[::-1])
        take = jnp.any(better) & ~first
        x_new = jnp.where(first, x_next, jnp.where(take, cands[last], x_i))
        cost_new = jnp.where(first, costs[-1], jnp.where(take, costs[last], cost_i))
        return x_new, cost_new, first | take


def _line_search(value) -> AbstractLineSearch:
    """`line_search=True`/`False` as a convenience for the strategies."""
    if isinstance(value, AbstractLineSearch):
        return value
    if isinstance(value, bool):
        return BacktrackingLineSearch() if value else FullStep()
    raise ValueError(f"IteratedEKF: line_search must be a line-search strategy or a bool, got {value!r}")


class IteratedEKF(_RandomWalkFilter):
    r"""The iterated EKF: Gauss–Newton on each step's MAP problem
    $\min_x \|z \ominus h(x)\|^2_{Q^{-1}} + \|x - x^-\|^2_{(P^-)^{-1}}$, with a fixed
    number of iterations. Iteration $i$ linearises at $x_i$ ($H_i$, $K_i$):

    $$x_{i+1} = x^- + K_i\big(z \ominus h(x_i) - H_i(x^- - x_i)\big)$$

    and the covariance is the Joseph form at the last linearisation. With one
    iteration it is the EKF; the random-walk model is that of `RecursiveEKF`. An
    iteration whose model solve fails is not taken (the previous iterate stands); only
    a failure of the first, EKF, linearisation fails the step.

    `line_search` says how a step is taken: `FullStep()` (the default; the undamped
    Gauss–Newton step) or `BacktrackingLineSearch()` (of the step fractions 1, 1/2,
    1/4, 1/8 the largest that lowers the MAP cost, none if none does: a model solve
    per fraction and iteration); `True` and `False` are conveniences for the two.

    **Arguments:** those of the random-walk model (see `RecursiveEKF`); `iterations`
    (default 3); `line_search` (default `FullStep()`).
    """

    iterations: int = eqx.field(static=True, default=3)
    line_search: AbstractLineSearch = eqx.field(default=FullStep(), converter=_line_search)

    def __check_init__(self):
        if self.iterations < 1:
            raise ValueError(f"IteratedEKF: iterations must be >= 1, got {self.iterations}")

    def init(self, model, z0):
        return self._prior(model)

    def _cost(self, model, x, x_prior, P_prior, z):
        n = model.num_actuators
        pred = model.predict(x[:n], x[n:])
        r = model.residual(z, model.measurement(pred.value, x[:n]))
        dx = x - x_prior
        cost = r @ psd_solve(self.Q, r) + dx @ psd_solve(P_prior, dx)
        return jnp.where(pred.ok & jnp.isfinite(cost), cost, jnp.inf)

    def step(self, model, state, z):
        x_prior, P_prior = self._predict(model, state, z)

        def cost(x):
            return self._cost(model, x, x_prior, P_prior, z)

        def iteration(carry, i):
            # One Gauss-Newton iteration, traced once for all of them (`lax.scan`).
            x_i, P, cost_i, result = carry
            h, H, result_i = linearized_measurement(model, x_i)
            residual = model.residual(z, h) - H @ (x_prior - x_i)
            x_next, P_next, _, _ = joseph_update(x_prior, P_prior, H, residual, self.Q,
                                                 self._updated(x_prior.shape[0]))
            result_i = with_finite_check(result_i, x_next, P_next)
            first = i == 0
            # The first iterate is the EKF update and must succeed; a later
            # relinearisation that fails (a load where the model has no solution) is
            # not taken, and the previous iterate stands.
            result = RESULTS.where(first, result_i, result)
            x_new, cost_new, take = self.line_search.choose(cost, x_i, x_next, cost_i,
                                                            result_i == RESULTS.successful, first)
            return (x_new, jnp.where(take, P_next, P), cost_new, result), None

        init = (x_prior, P_prior, jnp.array(jnp.inf, dtype=x_prior.dtype), RESULTS.successful)
        (x_i, P, _, result), _ = jax.lax.scan(iteration, init, jnp.arange(self.iterations))
        return self._finish(model, state, GaussianState(x_i, P, jnp.array(True)), result)


class UnscentedKF(_RandomWalkFilter):
    r"""The unscented Kalman filter on the random-walk model of `RecursiveEKF`.

    Sigma points $\mathcal X_0 = x^-$, $\mathcal X_{\pm i} = x^- \pm
    \sqrt{(k+\lambda)}\,[L]_i$ with $P^- = LL^\top$, $\lambda = \alpha^2(k+\kappa) - k$,
    are run through the model (vmapped); with weights $w^m, w^c$, and differences
    taken in the measurement's tangent space (the mean $\hat z$ on the manifold):

    $$\hat z = \textstyle\sum w^m_j h(\mathcal X_j),\quad S = \sum w^c_j (h_j \ominus \hat z)(h_j \ominus \hat z)^\top + Q,
      \quad P_{xz} = \sum w^c_j (\mathcal X_j - x^-)(h_j \ominus \hat z)^\top$$
    $$K = P_{xz}S^{-1},\qquad x = x^- + K(z \ominus \hat z),\qquad P = P^- - KSK^\top$$

    **Arguments:** those of the random-walk model (see `RecursiveEKF`); `alpha`,
    `beta`, `kappa` (defaults 1, 2, 0).
    """

    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0

    def init(self, model, z0):
        return self._prior(model)

    def step(self, model, state, z):
        n = model.num_actuators
        x_prior, P_prior = self._predict(model, state, z)
        k = x_prior.shape[0]
        lam = self.alpha**2 * (k + self.kappa) - k
        L = jnp.linalg.cholesky(symmetrize(P_prior))
        offsets = jnp.sqrt(k + lam) * L.T  # rows are the columns of L
        points = jnp.concatenate([x_prior[None], x_prior[None] + offsets, x_prior[None] - offsets])
        w_m = jnp.full(2 * k + 1, 1.0 / (2 * (k + lam))).at[0].set(lam / (k + lam))
        w_c = w_m.at[0].add(1 - self.alpha**2 + self.beta)
        pred = jax.vmap(lambda x: model.predict(x[:n], x[n:]))(points)
        h = jax.vmap(model.measurement)(pred.value, points[:, :n])
        z_hat = model.measurement_space.mean(h, w_m)
        dz = jax.vmap(lambda hj: model.residual(hj, z_hat))(h)
        dx = points - x_prior[None]
        S = symmetrize((w_c[:, None] * dz).T @ dz + self.Q)
        P_xz = (w_c[:, None] * dx).T @ dz
        K = jnp.where(self._updated(k)[:, None], psd_solve(S, P_xz.T).T, 0.0)
        x = x_prior + K @ model.residual(z, z_hat)
        # P⁻ − K Pxzᵀ − Pxz Kᵀ + K S Kᵀ: P⁻ − KSKᵀ for the optimal gain, and right for
        # a gain with consider rows zeroed.
        P = symmetrize(P_prior - K @ P_xz.T - P_xz @ K.T + K @ S @ K.T)
        return self._finish(model, state, GaussianState(x, P, jnp.array(True)), first_failure(pred.result))
