r"""Force filters behind one small interface.

A filter is an `eqx.Module` with `init(model, z0) -> state` and
`step(model, state, z) -> (state, FilterStep)`; `run_filter` scans it over a
measurement sequence. `model` is anything with `num_tendons`, `linearize(tau, F,
solver=) -> (p, J, C, ok)` and `predict(tau, F, solver=) -> (p, ok)`: a
`PlanarTendonRobot`, or a `LinearForceModel`.

Measurements are $z = [p; \tau] + v$, $v \sim N(0, Q)$, with $Q$ the covariance the
filter is told (Q/N for an N-average sensor).

Every filter takes `solver=`, the `ShootingSolver` of its model solves; the default
`ShootingSolver()` supports `jax.jacfwd` (J and C) and `jax.grad` through a filter.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from .._linalg import psd_solve, symmetrize
from .._results import RESULTS
from ..mechanics import ShootingSolver

from ._paper_ekf import paper_ekf_step


class FilterStep(eqx.Module):
    """What a filter reports at each step: the force mean (2,) and covariance (2, 2)
    in SI units, and whether the model solves behind this step succeeded (a failed
    step leaves the filter's state unchanged and is counted, never propagated)."""

    F_mean: Float[Array, "2"]
    F_cov: Float[Array, "2 2"]
    ok: Bool[Array, ""]


class AbstractForceFilter(eqx.Module):
    """A force filter: a strategy passed to `run_filter` and `monte_carlo`."""

    @abc.abstractmethod
    def init(self, model, z0: Array):
        """The initial state, given the first measurement (for sizes)."""

    @abc.abstractmethod
    def step(self, model, state, z: Array):
        """Consume one measurement; return `(new_state, FilterStep)`."""


def _mask(ok, new, old):
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old)


def _all_finite(*xs):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in xs]))


def _eye(n):
    return jnp.eye(n)


class PaperEKF(AbstractForceFilter):
    r"""The paper's filter (eqs. 19–20, see `paper_ekf_update`): each step re-linearises
    at $(z_\tau, \hat F_{t-1})$ with the fixed input covariance $\Sigma_F$; only the
    force mean is carried over."""

    Q: Float[Array, "m m"]
    Sigma_F: Float[Array, "2 2"]
    F0: Float[Array, "2"] = eqx.field(default_factory=lambda: jnp.zeros(2))
    solver: ShootingSolver = ShootingSolver()

    def init(self, model, z0):
        del model, z0
        return jnp.asarray(self.F0, dtype=float)

    def step(self, model, F_prev, z):
        mean, cov, result = paper_ekf_step(model, z, F_prev, self.Q, self.Sigma_F, solver=self.solver)
        m = z.shape[0]
        ok = (result == RESULTS.successful) & _all_finite(mean, cov)
        F_new = jnp.where(ok, mean[m:], F_prev)
        return F_new, FilterStep(F_new, jnp.where(ok, cov[m:, m:], jnp.nan), ok)


class GaussianState(eqx.Module):
    """Mean `x = [τ (n), F (2)]` and covariance `P` of a recursive filter."""

    x: Float[Array, " k"]
    P: Float[Array, "k k"]
    started: Bool[Array, ""]


class _RandomWalkFilter(AbstractForceFilter):
    """Shared by the recursive filters: a random walk on x = [τ, F].

    Prediction: $x^- = x$, $P^- = P + W$, $W = \\mathrm{blkdiag}(W_\\tau, W_F)$. At the
    first step the prior on τ is centred on the first τ measurement with covariance
    `tau0_scale`·Q_ττ (weak; it only fixes the linearisation point) and the force prior
    is $N(F_0, P_{F,0})$."""

    Q: eqx.AbstractVar[Array]
    W_tau: eqx.AbstractVar[Array]
    W_F: eqx.AbstractVar[Array]
    P_F0: eqx.AbstractVar[Array]
    F0: eqx.AbstractVar[Array]
    tau0_scale: eqx.AbstractVar[float]
    solver: eqx.AbstractVar[ShootingSolver]

    def init(self, model, z0):
        n = model.num_tendons
        x = jnp.concatenate([jnp.zeros(n), jnp.asarray(self.F0, dtype=float)])
        P = jnp.zeros((n + 2, n + 2)).at[n:, n:].set(self.P_F0)
        return GaussianState(x, P, jnp.array(False))

    def _predict(self, model, state, z):
        n = model.num_tendons
        x = jnp.where(state.started, state.x, state.x.at[:n].set(z[3:]))
        W = jnp.zeros_like(state.P).at[:n, :n].set(self.W_tau).at[n:, n:].set(self.W_F)
        P_start = state.P.at[:n, :n].set(self.tau0_scale * self.Q[3:, 3:])
        P = jnp.where(state.started, state.P + W, P_start)
        return x, P

    def _finish(self, model, state, x, P, ok):
        n = model.num_tendons
        ok = ok & _all_finite(x, P)
        new = _mask(ok, GaussianState(x, P, jnp.array(True)), state)
        return new, FilterStep(new.x[n:], jnp.where(ok, new.P[n:, n:], jnp.nan), ok)


def _measurement_jacobian(J, C):
    n = J.shape[1]
    return jnp.block([[J, C], [_eye(n), jnp.zeros((n, 2))]])


def _joseph_update(x_prior, P_prior, H, residual, Q):
    """Kalman update with the Joseph-form covariance (stable for any gain). Returns
    `(x, P, S, K)`: the posterior, the innovation covariance and the gain."""
    S = symmetrize(H @ P_prior @ H.T + Q)
    K = psd_solve(S, H @ P_prior).T
    x = x_prior + K @ residual
    A = _eye(P_prior.shape[0]) - K @ H
    P = symmetrize(A @ P_prior @ A.T + K @ Q @ K.T)
    return x, P, S, K


class JumpState(eqx.Module):
    """`GaussianState` plus the Willsky–Jones statistics of the candidate jump times."""

    x: Float[Array, " k"]
    P: Float[Array, "k k"]
    started: Bool[Array, ""]
    E: Float[Array, "M k 2"]  # how a unit force jump at each candidate time enters the error
    d: Float[Array, "M 2"]  # Σ Gᵀ S⁻¹ ν since each candidate time
    C: Float[Array, "M 2 2"]  # Σ Gᵀ S⁻¹ G
    active: Bool[Array, " M"]


class RecursiveEKF(_RandomWalkFilter):
    r"""A recursive EKF with a random-walk model of τ and F and the covariance
    carried across steps; τ is a state measured once per step.

    $$h(x) = [g(\tau, F); \tau],\qquad H = \begin{bmatrix} J & C \\ I & 0\end{bmatrix}
      \text{ at } x^-,\qquad S = HP^-H^\top + Q,\quad K = P^-H^\top S^{-1}$$
    $$x = x^- + K(z - h(x^-)),\qquad P = (I-KH)P^-(I-KH)^\top + KQK^\top$$

    **Force jumps** (`jump_window` M > 0): the generalised likelihood ratio test of
    Willsky & Jones (1976) for a jump ν in F at any of the last M steps θ. A jump at θ
    enters the prior error at θ as $E_\theta = [0; I]\,\nu$, propagates as
    $E \leftarrow (I - KH)E$ and shows in the innovations as $G = HE$; with
    $d_\theta = \sum G^\top S^{-1}\nu_t$ and $C_\theta = \sum G^\top S^{-1}G$ over the
    steps since θ, the statistic $\ell_\theta = d_\theta^\top C_\theta^{-1}d_\theta$ is
    χ²₂ under no jump. When $\max_\theta \ell_\theta$ exceeds `jump_threshold`, the
    estimate is corrected by the jump's estimate $\hat\nu = (C_\theta + P_{F,0}^{-1})^{-1}d_\theta$
    (its MAP with the prior $N(0, P_{F,0})$, which keeps a poorly observed direction's
    correction in the physical range), $x \leftarrow x + E_\theta\hat\nu$,
    $P \leftarrow P + E_\theta (C_\theta + P_{F,0}^{-1})^{-1}E_\theta^\top$,
    and the statistics restart. With this, `W_F` can be zero (a force that settles is
    no longer forgotten) and the filter still follows jumps.

    **Arguments:** `Q`; `W_tau` (n, n) and `W_F` (2, 2), the process noise per step
    (SI); `P_F0` the initial force covariance (default (50 mN)² per axis: the paper's
    forces, up to 100 mN per axis, lie within 2σ, where the paper's Σ_F = (10 mN)² is
    far too confident for test 2; much wider priors put the UKF's sigma points past
    the robot's buckling load, ≈ 0.18 N, where the model has no solution);
    `F0`; `tau0_scale`; `solver`; `jump_window` (default 0: no jump detection);
    `jump_threshold` (default 16, a χ²₂ tail of e⁻⁸ = 3.4·10⁻⁴ per candidate).
    """

    Q: Float[Array, "m m"]
    W_tau: Float[Array, "n n"]
    W_F: Float[Array, "2 2"]
    P_F0: Float[Array, "2 2"] = eqx.field(default_factory=lambda: jnp.eye(2) * 0.05**2)
    F0: Float[Array, "2"] = eqx.field(default_factory=lambda: jnp.zeros(2))
    tau0_scale: float = 100.0
    solver: ShootingSolver = ShootingSolver()
    jump_window: int = eqx.field(static=True, default=0)
    jump_threshold: float = 16.0

    def init(self, model, z0):
        state = super().init(model, z0)
        if self.jump_window <= 0:
            return state
        M, k = self.jump_window, state.x.shape[0]
        return JumpState(state.x, state.P, state.started, jnp.zeros((M, k, 2)), jnp.zeros((M, 2)),
                         jnp.zeros((M, 2, 2)), jnp.zeros(M, dtype=bool))

    def step(self, model, state, z):
        n = model.num_tendons
        x_prior, P_prior = self._predict(model, state, z)
        p, J, C, ok = model.linearize(x_prior[:n], x_prior[n:], solver=self.solver)
        h = jnp.concatenate([p, x_prior[:n]])
        H = _measurement_jacobian(J, C)
        x, P, S, K = _joseph_update(x_prior, P_prior, H, z - h, self.Q)
        if self.jump_window <= 0:
            return self._finish(model, state, x, P, ok)
        k = x.shape[0]
        # A new candidate: a jump just before this measurement (not at the first step).
        E0 = jnp.zeros((k, 2)).at[n:].set(jnp.eye(2))
        E = jnp.concatenate([state.E[1:], E0[None]])
        d = jnp.concatenate([state.d[1:], jnp.zeros((1, 2))])
        Cm = jnp.concatenate([state.C[1:], jnp.zeros((1, 2, 2))])
        active = jnp.concatenate([state.active[1:], state.started[None]])
        G = jnp.einsum("ij,mjk->mik", H, E)  # (M, m, 2)
        SiG = jax.vmap(lambda g: psd_solve(S, g))(G)
        d = d + jnp.einsum("mik,i->mk", SiG, z - h)
        Cm = Cm + jnp.einsum("mik,mil->mkl", G, SiG)
        E = jnp.einsum("ij,mjk->mik", jnp.eye(k) - K @ H, E)
        Cm_safe = jnp.where(active[:, None, None], Cm, jnp.eye(2)) + _DIFF_JITTER * jnp.eye(2)
        stat = jnp.where(active, _quad2(Cm_safe, d), 0.0)
        best = jnp.argmax(stat)
        jump = stat[best] > self.jump_threshold
        # the jump's MAP under the prior N(0, P_F0), which keeps a poorly observed
        # direction's correction within the physical range
        Cinv = _inv2(Cm_safe[best] + psd_solve(self.P_F0, jnp.eye(2)))
        nu = Cinv @ d[best]
        x = jnp.where(jump, x + E[best] @ nu, x)
        P = jnp.where(jump, symmetrize(P + E[best] @ Cinv @ E[best].T), P)
        keep = ~jump
        new = JumpState(x, P, jnp.array(True), E, d * keep, Cm * keep, active & keep)
        ok = ok & _all_finite(x, P)
        new = _mask(ok, new, state)
        return new, FilterStep(new.x[n:], jnp.where(ok, new.P[n:, n:], jnp.nan), ok)


class IteratedEKF(_RandomWalkFilter):
    r"""The iterated EKF: Gauss–Newton on each step's MAP problem
    $\min_x \|z - h(x)\|^2_{Q^{-1}} + \|x - x^-\|^2_{(P^-)^{-1}}$, with a fixed number
    of iterations. Iteration $i$ linearises at $x_i$ ($H_i$, $K_i$):

    $$x_{i+1} = x^- + K_i\big(z - h(x_i) - H_i(x^- - x_i)\big)$$

    and the covariance is the Joseph form at the last linearisation. With one
    iteration it is the EKF; the random-walk model is that of `RecursiveEKF`. An
    iteration whose model solve fails is not taken (the previous iterate stands); only
    a failure of the first, EKF, linearisation fails the step.

    `line_search=True` damps the Gauss–Newton steps after the first: of the step
    fractions 1, 1/2, 1/4, 1/8 the largest that lowers the MAP cost is taken, none if
    none does (4 extra model solves per iteration: about 3× slower). The tests check
    that the undamped iteration already lands on the step's MAP (found independently
    by SciPy) after a force jump.
    """

    Q: Float[Array, "m m"]
    W_tau: Float[Array, "n n"]
    W_F: Float[Array, "2 2"]
    P_F0: Float[Array, "2 2"] = eqx.field(default_factory=lambda: jnp.eye(2) * 0.05**2)
    F0: Float[Array, "2"] = eqx.field(default_factory=lambda: jnp.zeros(2))
    tau0_scale: float = 100.0
    solver: ShootingSolver = ShootingSolver()
    iterations: int = eqx.field(static=True, default=3)
    line_search: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        if self.iterations < 1:
            raise ValueError(f"IteratedEKF: iterations must be >= 1, got {self.iterations}")

    def _cost(self, model, x, x_prior, P_prior, z):
        n = model.num_tendons
        p, ok = model.predict(x[:n], x[n:], solver=self.solver)
        r = z - jnp.concatenate([p, x[:n]])
        d = x - x_prior
        cost = r @ psd_solve(self.Q, r) + d @ psd_solve(P_prior, d)
        return jnp.where(ok & jnp.isfinite(cost), cost, jnp.inf)

    def step(self, model, state, z):
        n = model.num_tendons
        x_prior, P_prior = self._predict(model, state, z)
        alphas = jnp.array(_LINE_SEARCH_STEPS)

        def iteration(carry, i):
            # One Gauss-Newton iteration, traced once for all of them (`lax.scan`).
            x_i, P, cost_i, ok = carry
            p, J, C, ok_i = model.linearize(x_i[:n], x_i[n:], solver=self.solver)
            H = _measurement_jacobian(J, C)
            h = jnp.concatenate([p, x_i[:n]])
            residual = z - h - H @ (x_prior - x_i)
            x_next, P_next, _, _ = _joseph_update(x_prior, P_prior, H, residual, self.Q)
            ok_i = ok_i & _all_finite(x_next, P_next)
            first = i == 0
            # The first iterate is the EKF update and must succeed; a later
            # relinearisation that fails (a load where the model has no solution) is
            # not taken, and the previous iterate stands.
            ok = jnp.where(first, ok_i, ok)
            if not self.line_search:
                take = first | ok_i
                return (jnp.where(take, x_next, x_i), jnp.where(take, P_next, P), cost_i, ok), None
            # Gauss-Newton with a backtracking line search on the step's MAP cost: the
            # largest of the step fractions that lowers the cost is taken, none (or a
            # failed model solve) leaves the previous iterate standing. The first
            # iteration takes the full step and records its cost.
            cands = x_i + alphas[:, None] * (x_next - x_i)
            costs = jax.vmap(lambda x: self._cost(model, x, x_prior, P_prior, z))(cands)
            better = ok_i & (costs < cost_i)
            last = len(_LINE_SEARCH_STEPS) - 1 - jnp.argmax(better[::-1])
            take = jnp.any(better) & ~first
            x_new = jnp.where(first, x_next, jnp.where(take, cands[last], x_i))
            cost_new = jnp.where(first, costs[-1], jnp.where(take, costs[last], cost_i))
            P_new = jnp.where(first | take, P_next, P)
            return (x_new, P_new, cost_new, ok), None

        init = (x_prior, P_prior, jnp.array(jnp.inf, dtype=x_prior.dtype), jnp.array(False))
        (x_i, P, _, ok), _ = jax.lax.scan(iteration, init, jnp.arange(self.iterations))
        return self._finish(model, state, x_i, P, ok)


#: The step fractions of `IteratedEKF`'s line search, smallest first (the full step last).
_LINE_SEARCH_STEPS = (0.125, 0.25, 0.5, 1.0)


class UnscentedKF(_RandomWalkFilter):
    r"""The unscented Kalman filter on the random-walk model of `RecursiveEKF`.

    Sigma points $\mathcal X_0 = x^-$, $\mathcal X_{\pm i} = x^- \pm
    \sqrt{(k+\lambda)}\,[L]_i$ with $P^- = LL^\top$, $\lambda = \alpha^2(k+\kappa) - k$,
    are run through the model (vmapped); with weights $w^m, w^c$:

    $$\hat z = \sum w^m_j h(\mathcal X_j),\quad S = \sum w^c_j (h_j - \hat z)(h_j - \hat z)^\top + Q,
      \quad P_{xz} = \sum w^c_j (\mathcal X_j - x^-)(h_j - \hat z)^\top$$
    $$K = P_{xz}S^{-1},\qquad x = x^- + K(z - \hat z),\qquad P = P^- - KSK^\top$$
    """

    Q: Float[Array, "m m"]
    W_tau: Float[Array, "n n"]
    W_F: Float[Array, "2 2"]
    P_F0: Float[Array, "2 2"] = eqx.field(default_factory=lambda: jnp.eye(2) * 0.05**2)
    F0: Float[Array, "2"] = eqx.field(default_factory=lambda: jnp.zeros(2))
    tau0_scale: float = 100.0
    solver: ShootingSolver = ShootingSolver()
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0

    def step(self, model, state, z):
        n = model.num_tendons
        k = n + 2
        x_prior, P_prior = self._predict(model, state, z)
        lam = self.alpha**2 * (k + self.kappa) - k
        L = jnp.linalg.cholesky(symmetrize(P_prior))
        offsets = jnp.sqrt(k + lam) * L.T  # rows are the columns of L
        points = jnp.concatenate([x_prior[None], x_prior + offsets, x_prior - offsets])
        w_m = jnp.full(2 * k + 1, 1.0 / (2 * (k + lam))).at[0].set(lam / (k + lam))
        w_c = w_m.at[0].add(1 - self.alpha**2 + self.beta)
        p, ok = jax.vmap(lambda x: model.predict(x[:n], x[n:], solver=self.solver))(points)
        h = jnp.concatenate([p, points[:, :n]], axis=1)
        z_hat = w_m @ h
        dz = h - z_hat
        dx = points - x_prior
        S = symmetrize((w_c[:, None] * dz).T @ dz + self.Q)
        P_xz = (w_c[:, None] * dx).T @ dz
        K = psd_solve(S, P_xz.T).T
        x = x_prior + K @ (z - z_hat)
        P = symmetrize(P_prior - K @ S @ K.T)
        return self._finish(model, state, x, P, jnp.all(ok))


class WindowState(eqx.Module):
    zs: Float[Array, "K m"]  # ring buffer of the last K measurements
    taus: Float[Array, "K n"]  # the current estimates of each buffered step's τ_t
    valid: Bool[Array, " K"]
    F: Float[Array, "2"]


class SlidingWindowMAP(AbstractForceFilter):
    r"""Sliding-window MAP: the force that best explains the last `window`
    measurements, assuming it is constant over the window, with each step's τ_t an
    unknown that is also measured (the factor-graph formulation of current work):

    $$(\hat F, \hat\tau_t) = \arg\min \sum_{t \in \text{window}}
       \big\|z_t - [g(\tau_t, F); \tau_t]\big\|^2_{Q^{-1}}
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
    P_F0: Float[Array, "2 2"] = eqx.field(default_factory=lambda: jnp.eye(2) * 0.2**2)
    F0: Float[Array, "2"] = eqx.field(default_factory=lambda: jnp.zeros(2))
    iterations: int = eqx.field(static=True, default=2)
    solver: ShootingSolver = ShootingSolver()

    def __check_init__(self):
        if self.window < 1 or self.iterations < 1:
            raise ValueError(
                f"SlidingWindowMAP: window and iterations must be >= 1, got {self.window}, {self.iterations}")

    def init(self, model, z0):
        K, n = self.window, model.num_tendons
        return WindowState(
            jnp.zeros((K, z0.shape[0])),
            jnp.zeros((K, n)),
            jnp.zeros(K, dtype=bool),
            jnp.asarray(self.F0, dtype=float),
        )

    def step(self, model, state, z):
        zs, taus, valid = _push(state, z)
        w = valid.astype(float)
        F, taus, ok, _, S = _window_gauss_newton(
            model, self.solver, zs, taus, state.F, valid, w, self.Q, self.P_F0, self.F0,
            self.iterations, update_last=True)
        cov = symmetrize(psd_solve(S, jnp.eye(S.shape[0])))
        new = _mask(ok, WindowState(zs, taus, valid, F), _restart(zs, valid, z, self.F0))
        return new, FilterStep(new.F, jnp.where(ok, cov, jnp.nan), ok)


def _window_gauss_newton(model, solver, zs, taus, F, valid, w, Q, P_F0, F0, iterations, *,
                         update_last):
    """`iterations` Gauss–Newton linearisations of a window's MAP problem (each τ_t
    eliminated by its Schur complement), in one `lax.scan` (one traced linearisation of
    the buffer). The window's steps are weighted by `w` (1 inside, 0 outside); every
    valid step's τ_t follows the force update. With `update_last=False` the last
    linearisation only evaluates (the adaptive window tests at it).

    Returns `(F, taus, ok, terms, S)`: the estimates, whether every model solve and
    update succeeded, and the last linearisation's terms and information S."""
    w_all = valid.astype(float)
    Q_inv = psd_solve(Q, jnp.eye(Q.shape[0]))
    prior_info = psd_solve(P_F0, jnp.eye(P_F0.shape[0]))

    def iteration(carry, i):
        F, taus, ok = carry
        terms = _window_terms(model, solver, zs, taus, F, valid, Q_inv)
        S = jnp.sum(terms.Lam * w[:, None, None], axis=0) + prior_info
        b = jnp.sum(terms.beta * w[:, None], axis=0)
        dF = psd_solve(S, b - prior_info @ (F - F0))
        dtau = terms.g - jnp.einsum("kia,a->ki", terms.G, dF)
        update = (i < iterations - 1) | update_last
        ok = ok & terms.ok & (~update | _all_finite(dF, dtau, S))
        take = ok & update
        F = jnp.where(take, F + dF, F)
        taus = jnp.where(take, taus + dtau * w_all[:, None], taus)
        return (F, taus, ok), (terms, S)

    (F, taus, ok), (terms, S) = jax.lax.scan(iteration, (F, taus, jnp.array(True)), jnp.arange(iterations))
    last = jax.tree_util.tree_map(lambda a: a[-1], (terms, S))
    return F, taus, ok, *last


class _WindowTerms(eqx.Module):
    Lam: Array  # (K, 2, 2) each step's information on F, its τ_t eliminated
    beta: Array  # (K, 2) each step's reduced gradient b_F − I_Fτ I_ττ⁻¹ b_τ
    G: Array  # (K, n, 2) I_ττ⁻¹ I_τF
    g: Array  # (K, n) I_ττ⁻¹ b_τ
    ok: Array  # every valid step's model solve succeeded


def _push(state, z):
    """Append measurement z to the ring buffer; the new step's τ starts at its
    measurement (and so do the padding entries)."""
    zs = jnp.concatenate([state.zs[1:], z[None]])
    valid = jnp.concatenate([state.valid[1:], jnp.array([True])])
    taus = jnp.concatenate([state.taus[1:], z[None, 3:]])
    taus = jnp.where(valid[:, None], taus, z[3:])
    return zs, taus, valid


def _restart(zs, valid, z, F0):
    return WindowState(zs, jnp.where(valid[:, None], zs[:, 3:], z[3:]), valid, jnp.asarray(F0, dtype=float))


def _window_terms(model, solver, zs, taus, F, valid, Q_inv) -> _WindowTerms:
    """One Gauss–Newton linearisation of every buffered step at (τ_t, F): the
    per-step Schur-complement terms of the block-arrow normal equations."""
    n = model.num_tendons
    w = valid.astype(float)
    p, J, C, ok_t = jax.vmap(lambda t: model.linearize(t, F, solver=solver))(taus)
    A = jax.vmap(_measurement_jacobian)(J, C)  # (K, m, n+2)
    r = zs - jnp.concatenate([p, taus], axis=1)  # (K, m)
    info = jnp.einsum("kai,ab,kbj->kij", A, Q_inv, A) * w[:, None, None]
    grad = jnp.einsum("kai,ab,kb->ki", A, Q_inv, r) * w[:, None]
    I_tt = info[:, :n, :n] + (1 - w)[:, None, None] * jnp.eye(n)  # padding: identity
    I_tF, I_FF = info[:, :n, n:], info[:, n:, n:]
    G = jax.vmap(psd_solve)(I_tt, I_tF)  # I_tt⁻¹ I_τF  (K, n, 2)
    g = jax.vmap(psd_solve)(I_tt, grad[:, :n])  # I_tt⁻¹ b_τ  (K, n)
    Lam = I_FF - jnp.einsum("kia,kib->kab", I_tF, G)
    beta = grad[:, n:] - jnp.einsum("kia,ki->ka", I_tF, g)
    return _WindowTerms(Lam, beta, G, g, jnp.all(ok_t | ~valid))


_DIFF_JITTER = 1e-12  # N², keeps P_h - P_window invertible for equal windows


def _inv2(A):
    """Inverse of a batch of symmetric 2×2 matrices, in closed form."""
    a, b, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 1]
    det = a * d - b * b
    return jnp.stack([jnp.stack([d, -b], -1), jnp.stack([-b, a], -1)], -2) / det[..., None, None]


def _quad2(A, x):
    """xᵀA⁻¹x for batches of symmetric positive-definite 2×2 A."""
    a, b, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 1]
    x0, x1 = x[..., 0], x[..., 1]
    return (d * x0 * x0 - 2 * b * x0 * x1 + a * x1 * x1) / (a * d - b * b)


class AdaptiveWindowState(eqx.Module):
    zs: Float[Array, "K m"]
    taus: Float[Array, "K n"]
    valid: Bool[Array, " K"]
    F: Float[Array, "2"]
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
    (default 2: a Gauss–Newton step over the window, then the test); `solver`.
    """

    Q: Float[Array, "m m"]
    max_window: int = eqx.field(static=True, default=100)
    threshold: float = 16.0
    levels: int = eqx.field(static=True, default=3)
    P_F0: Float[Array, "2 2"] = eqx.field(default_factory=lambda: jnp.eye(2) * 0.2**2)
    F0: Float[Array, "2"] = eqx.field(default_factory=lambda: jnp.zeros(2))
    iterations: int = eqx.field(static=True, default=2)
    solver: ShootingSolver = ShootingSolver()

    def __check_init__(self):
        if self.max_window < 1 or self.iterations < 1 or self.levels < 0:
            raise ValueError("AdaptiveWindowMAP: max_window and iterations must be >= 1, levels >= 0")

    def init(self, model, z0):
        K, n = self.max_window, model.num_tendons
        return AdaptiveWindowState(jnp.zeros((K, z0.shape[0])), jnp.zeros((K, n)),
                                   jnp.zeros(K, dtype=bool), jnp.asarray(self.F0, dtype=float),
                                   jnp.array(0))

    def step(self, model, state, z):
        K = self.max_window
        zs, taus, valid = _push(state, z)
        age = jnp.arange(K)[::-1]  # 0 for the newest measurement
        w_all = valid.astype(float)
        w = (valid & (age <= state.length)).astype(float)  # last step's window, grown by one
        prior_info = psd_solve(self.P_F0, jnp.eye(self.P_F0.shape[0]))
        F, taus, ok, terms, _ = _window_gauss_newton(
            model, self.solver, zs, taus, state.F, valid, w, self.Q, self.P_F0, self.F0,
            self.iterations, update_last=False)
        # Every window's estimate, h = 1…K (clipped to the steps seen so far).
        lengths = jnp.minimum(jnp.arange(1, K + 1), jnp.sum(valid))
        Lam_suffix = jnp.cumsum(terms.Lam[::-1] * w_all[::-1, None, None], axis=0)[lengths - 1]
        beta_suffix = jnp.cumsum(terms.beta[::-1] * w_all[::-1, None], axis=0)[lengths - 1]
        P_h = _inv2(Lam_suffix + prior_info)
        F_h = F + jnp.einsum("hij,hj->hi", P_h, beta_suffix - prior_info @ (F - self.F0))
        # Change-point tests, binary segmentation from the whole buffer.
        j = jnp.array(K - 1)
        for _ in range(self.levels):
            stat = _quad2(P_h - P_h[j] + _DIFF_JITTER * jnp.eye(2), F_h - F_h[j])
            stat = jnp.where(lengths < lengths[j], stat, 0.0)
            best = jnp.argmax(stat)
            j = jnp.where(stat[best] > self.threshold, best, j)
        F_new, cov = F_h[j], P_h[j]
        taus_new = taus + (terms.g - jnp.einsum("kia,a->ki", terms.G, F_new - F)) * w_all[:, None]
        ok = ok & _all_finite(F_new, cov, taus_new)
        new = AdaptiveWindowState(zs, taus_new, valid, F_new, lengths[j])
        restart = _restart(zs, valid, z, self.F0)
        restart = AdaptiveWindowState(restart.zs, restart.taus, valid, restart.F, jnp.array(0))
        new = _mask(ok, new, restart)
        return new, FilterStep(new.F, jnp.where(ok, cov, jnp.nan), ok)


def symmetrize_batch(A):
    return 0.5 * (A + jnp.swapaxes(A, -1, -2))


def run_filter(filt: AbstractForceFilter, model, zs: Float[Array, "T m"]) -> FilterStep:
    """Run a filter over measurements `zs` (T, m) with `lax.scan`; returns the
    `FilterStep` of every step, stacked along a leading time axis."""
    state = filt.init(model, zs[0])

    def body(state, z):
        return filt.step(model, state, z)

    _, steps = jax.lax.scan(body, state, zs)
    return steps
