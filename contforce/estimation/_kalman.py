r"""Recursive Gaussian filters on a random walk of $x = [\tau, F]$: the EKF (with a
jump test), the iterated EKF and the unscented Kalman filter."""

from __future__ import annotations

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
    information_inverse,
    joseph_update,
    linearized_measurement,
    mahalanobis,
    mask,
)


class GaussianState(eqx.Module):
    """Mean `x = [τ (n), F (d)]` and covariance `P` of a recursive filter."""

    x: Float[Array, " k"]
    P: Float[Array, "k k"]
    started: Bool[Array, ""]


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
    has no solution); `F0` the initial force (default 0); `tau0_scale`.
    """

    Q: Float[Array, "m m"]
    W_tau: Float[Array, "n n"]
    W_F: Float[Array, "d d"] | float
    P_F0: Float[Array, "d d"] | float = 0.05**2
    F0: Float[Array, " d"] | float = 0.0
    tau0_scale: float = 100.0

    def init(self, model, z0):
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
        restart = self.init(model, None)
        new = mask(ok, new, mask(solve_failed, restart, state))
        return new, FilterStep(new.x[n:], jnp.where(ok, new.P[n:, n:], jnp.nan), result)


class JumpState(eqx.Module):
    """`GaussianState` plus the Willsky–Jones statistics of the candidate jump times."""

    x: Float[Array, " k"]
    P: Float[Array, "k k"]
    started: Bool[Array, ""]
    E: Float[Array, "M k d"]  # how a unit force jump at each candidate time enters the error
    d: Float[Array, "M d"]  # Σ Gᵀ S⁻¹ ν since each candidate time
    C: Float[Array, "M d d"]  # Σ Gᵀ S⁻¹ G
    active: Bool[Array, " M"]


class RecursiveEKF(_RandomWalkFilter):
    r"""A recursive EKF with a random-walk model of τ and F and the covariance
    carried across steps; τ is a state measured once per step.

    $$h(x) = [g(\tau, F); \tau],\qquad H = \begin{bmatrix} J & C \\ I & 0\end{bmatrix}
      \text{ at } x^-,\qquad S = HP^-H^\top + Q,\quad K = P^-H^\top S^{-1}$$
    $$x = x^- + K(z \ominus h(x^-)),\qquad P = (I-KH)P^-(I-KH)^\top + KQK^\top$$

    **Force jumps** (`jump_window` M > 0): the generalised likelihood ratio test of
    Willsky & Jones (1976) for a jump ν in F at any of the last M steps θ. A jump at θ
    enters the prior error at θ as $E_\theta = [0; I]\,\nu$, propagates as
    $E \leftarrow (I - KH)E$ and shows in the innovations as $G = HE$; with
    $d_\theta = \sum G^\top S^{-1}\nu_t$ and $C_\theta = \sum G^\top S^{-1}G$ over the
    steps since θ, the statistic $\ell_\theta = d_\theta^\top C_\theta^{-1}d_\theta$ is
    χ²_d under no jump. When $\max_\theta \ell_\theta$ exceeds `jump_threshold`, the
    estimate is corrected by the jump's estimate $\hat\nu = (C_\theta + P_{F,0}^{-1})^{-1}d_\theta$
    (its MAP with the prior $N(0, P_{F,0})$, which keeps a poorly observed direction's
    correction in the physical range), $x \leftarrow x + E_\theta\hat\nu$,
    $P \leftarrow P + E_\theta (C_\theta + P_{F,0}^{-1})^{-1}E_\theta^\top$,
    and the statistics restart. With this, `W_F` can be zero (a force that settles is
    no longer forgotten) and the filter still follows jumps.

    **Arguments:** those of the random-walk model (`Q`, `W_tau`, `W_F`, `P_F0`, `F0`,
    `tau0_scale`; see `_RandomWalkFilter`); `jump_window` (default 0: no jump
    detection); `jump_threshold` (default 16, a χ²₂ tail of e⁻⁸ = 3.4·10⁻⁴ per
    candidate).
    """

    jump_window: int = eqx.field(static=True, default=0)
    jump_threshold: float = 16.0

    def init(self, model, z0):
        state = super().init(model, z0)
        if self.jump_window <= 0:
            return state
        M, k, d = self.jump_window, state.x.shape[0], model.load_dim
        return JumpState(state.x, state.P, state.started, jnp.zeros((M, k, d)), jnp.zeros((M, d)),
                         jnp.zeros((M, d, d)), jnp.zeros(M, dtype=bool))

    def step(self, model, state, z):
        n, d = model.num_actuators, model.load_dim
        x_prior, P_prior = self._predict(model, state, z)
        h, H, result = linearized_measurement(model, x_prior)
        nu = model.residual(z, h)
        x, P, S, K = joseph_update(x_prior, P_prior, H, nu, self.Q)
        if self.jump_window <= 0:
            return self._finish(model, state, GaussianState(x, P, jnp.array(True)), result)
        k = x.shape[0]
        eye_d = jnp.eye(d)
        # A new candidate: a jump just before this measurement (not at the first step).
        E0 = jnp.zeros((k, d)).at[n:].set(eye_d)
        E = jnp.concatenate([state.E[1:], E0[None]])
        dsum = jnp.concatenate([state.d[1:], jnp.zeros((1, d))])
        Cm = jnp.concatenate([state.C[1:], jnp.zeros((1, d, d))])
        active = jnp.concatenate([state.active[1:], state.started[None]])
        G = jnp.einsum("ij,mjk->mik", H, E)  # (M, m, d)
        SiG = jax.vmap(lambda g: psd_solve(S, g))(G)
        dsum = dsum + jnp.einsum("mik,i->mk", SiG, nu)
        Cm = Cm + jnp.einsum("mik,mil->mkl", G, SiG)
        E = jnp.einsum("ij,mjk->mik", jnp.eye(k) - K @ H, E)
        Cm_safe = jnp.where(active[:, None, None], Cm, eye_d) + DIFF_JITTER * eye_d
        stat = jnp.where(active, mahalanobis(Cm_safe, dsum), 0.0)
        best = jnp.argmax(stat)
        jump = stat[best] > self.jump_threshold
        # the jump's MAP under the prior N(0, P_F0), which keeps a poorly observed
        # direction's correction within the physical range
        Cinv = information_inverse(Cm_safe[best] + information_inverse(as_matrix(self.P_F0, d)))
        jump_mean = Cinv @ dsum[best]
        x = jnp.where(jump, x + E[best] @ jump_mean, x)
        P = jnp.where(jump, symmetrize(P + E[best] @ Cinv @ E[best].T), P)
        keep = ~jump
        new = JumpState(x, P, jnp.array(True), E, dsum * keep, Cm * keep, active & keep)
        return self._finish(model, state, new, result)


#: The step fractions of `IteratedEKF`'s line search, smallest first (the full step last).
_LINE_SEARCH_STEPS = (0.125, 0.25, 0.5, 1.0)


class IteratedEKF(_RandomWalkFilter):
    r"""The iterated EKF: Gauss–Newton on each step's MAP problem
    $\min_x \|z \ominus h(x)\|^2_{Q^{-1}} + \|x - x^-\|^2_{(P^-)^{-1}}$, with a fixed
    number of iterations. Iteration $i$ linearises at $x_i$ ($H_i$, $K_i$):

    $$x_{i+1} = x^- + K_i\big(z \ominus h(x_i) - H_i(x^- - x_i)\big)$$

    and the covariance is the Joseph form at the last linearisation. With one
    iteration it is the EKF; the random-walk model is that of `RecursiveEKF`. An
    iteration whose model solve fails is not taken (the previous iterate stands); only
    a failure of the first, EKF, linearisation fails the step.

    `line_search=True` damps the Gauss–Newton steps after the first: of the step
    fractions 1, 1/2, 1/4, 1/8 the largest that lowers the MAP cost is taken, none if
    none does (4 extra model solves per iteration: about 3× slower). The tests check
    that the undamped iteration already lands on the step's MAP (found independently
    by SciPy) after a force jump.

    **Arguments:** those of the random-walk model (see `RecursiveEKF`); `iterations`
    (default 3); `line_search` (default False).
    """

    iterations: int = eqx.field(static=True, default=3)
    line_search: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        if self.iterations < 1:
            raise ValueError(f"IteratedEKF: iterations must be >= 1, got {self.iterations}")

    def _cost(self, model, x, x_prior, P_prior, z):
        n = model.num_actuators
        pred = model.predict(x[:n], x[n:])
        r = model.residual(z, model.measurement(pred.value, x[:n]))
        dx = x - x_prior
        cost = r @ psd_solve(self.Q, r) + dx @ psd_solve(P_prior, dx)
        return jnp.where(pred.ok & jnp.isfinite(cost), cost, jnp.inf)

    def step(self, model, state, z):
        x_prior, P_prior = self._predict(model, state, z)
        alphas = jnp.array(_LINE_SEARCH_STEPS)

        def iteration(carry, i):
            # One Gauss-Newton iteration, traced once for all of them (`lax.scan`).
            x_i, P, cost_i, result = carry
            h, H, result_i = linearized_measurement(model, x_i)
            residual = model.residual(z, h) - H @ (x_prior - x_i)
            x_next, P_next, _, _ = joseph_update(x_prior, P_prior, H, residual, self.Q)
            result_i = with_finite_check(result_i, x_next, P_next)
            ok_i = result_i == RESULTS.successful
            first = i == 0
            # The first iterate is the EKF update and must succeed; a later
            # relinearisation that fails (a load where the model has no solution) is
            # not taken, and the previous iterate stands.
            result = RESULTS.where(first, result_i, result)
            if not self.line_search:
                take = first | ok_i
                return (jnp.where(take, x_next, x_i), jnp.where(take, P_next, P), cost_i, result), None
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
            return (x_new, P_new, cost_new, result), None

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

    def step(self, model, state, z):
        n = model.num_actuators
        x_prior, P_prior = self._predict(model, state, z)
        k = x_prior.shape[0]
        lam = self.alpha**2 * (k + self.kappa) - k
        L = jnp.linalg.cholesky(symmetrize(P_prior))
        offsets = jnp.sqrt(k + lam) * L.T  # rows are the columns of L
        points = jnp.concatenate([x_prior[None], x_prior + offsets, x_prior - offsets])
        w_m = jnp.full(2 * k + 1, 1.0 / (2 * (k + lam))).at[0].set(lam / (k + lam))
        w_c = w_m.at[0].add(1 - self.alpha**2 + self.beta)
        pred = jax.vmap(lambda x: model.predict(x[:n], x[n:]))(points)
        h = jax.vmap(model.measurement)(pred.value, points[:, :n])
        z_hat = model.measurement_space.mean(h, w_m)
        dz = jax.vmap(lambda hj: model.residual(hj, z_hat))(h)
        dx = points - x_prior
        S = symmetrize((w_c[:, None] * dz).T @ dz + self.Q)
        P_xz = (w_c[:, None] * dx).T @ dz
        K = psd_solve(S, P_xz.T).T
        x = x_prior + K @ model.residual(z, z_hat)
        P = symmetrize(P_prior - K @ S @ K.T)
        return self._finish(model, state, GaussianState(x, P, jnp.array(True)), first_failure(pred.result))
