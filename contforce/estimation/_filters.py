r"""Force filters behind one small interface: `init(robot, z0) -> state`,
`step(robot, state, z) -> (state, FilterStep)`, and `run_filter` over a sequence."""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from .._linalg import psd_solve, symmetrize
from .._results import RESULTS
from ..mechanics import PlanarTendonRobot, ShootingSolver, tip_pose_and_jacobians
from ._paper_ekf import paper_ekf_step


class FilterStep(eqx.Module):
    """What a filter reports at each step: the force mean (2,) and covariance (2, 2)
    in SI units, and whether the model solve behind this step succeeded (a failed
    step leaves the filter's state unchanged and is counted, never propagated)."""

    F_mean: Float[Array, "2"]
    F_cov: Float[Array, "2 2"]
    ok: Bool[Array, ""]


class AbstractForceFilter(eqx.Module):
    """A force filter: a strategy passed to `run_filter` and the Monte Carlo."""

    @abc.abstractmethod
    def init(self, robot: PlanarTendonRobot, z0: Array):
        """The initial state, given the first measurement (for sizes and τ)."""

    @abc.abstractmethod
    def step(self, robot: PlanarTendonRobot, state, z: Array):
        """Consume one measurement; return `(new_state, FilterStep)`."""


def _mask(ok, new, old):
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old)


class PaperEKF(AbstractForceFilter):
    r"""The paper's filter (eqs. 19–20, `paper_ekf_update`): each step re-linearises at
    $(z_\tau, \hat F_{t-1})$ with the fixed input covariance $\Sigma_F$; only the force
    mean is carried over. `Q` is the measurement covariance the filter is told
    (Q/N for an N-average sensor)."""

    Q: Float[Array, "m m"]
    Sigma_F: Float[Array, "2 2"]
    F0: Float[Array, "2"] = eqx.field(default_factory=lambda: jnp.zeros(2))
    solver: ShootingSolver = ShootingSolver()

    def init(self, robot, z0):
        del robot, z0
        return jnp.asarray(self.F0, dtype=float)

    def step(self, robot, F_prev, z):
        mean, cov, result = paper_ekf_step(robot, z, F_prev, self.Q, self.Sigma_F, solver=self.solver)
        m = z.shape[0]
        ok = (result == RESULTS.successful) & jnp.all(jnp.isfinite(mean)) & jnp.all(jnp.isfinite(cov))
        F_new = jnp.where(ok, mean[m:], F_prev)
        return F_new, FilterStep(F_new, jnp.where(ok, cov[m:, m:], jnp.nan), ok)


class RecursiveEKFState(eqx.Module):
    x: Float[Array, " k"]  # [τ (n), F (2)]
    P: Float[Array, "k k"]
    started: Bool[Array, ""]


class RecursiveEKF(AbstractForceFilter):
    r"""A recursive EKF with a random-walk model of the actuation and the force.

    State $x = [\tau, F]$ with covariance $P$ carried across steps. Per step:

    $$x^- = x,\qquad P^- = P + W,\qquad W = \mathrm{blkdiag}(W_\tau, W_F)$$
    $$h(x) = [g(\tau, F); \tau],\qquad
      H = \begin{bmatrix} J & C \\ I & 0 \end{bmatrix}\ \text{at}\ x^-$$
    $$S = H P^- H^\top + Q,\quad K = P^- H^\top S^{-1},\quad x = x^- + K(z - h(x^-))$$
    $$P = (I - KH)P^-(I - KH)^\top + K Q K^\top \quad\text{(Joseph form)}$$

    τ is a state measured once per step (not reused as an input). On the first step
    the prior on τ is centred on the first τ measurement with covariance
    `tau0_scale`·Q_ττ (a weak prior that only fixes the linearisation point); the
    force prior is $N(F_0, P_{F,0})$.

    **Arguments:** `Q` the measurement covariance the filter is told; `W_tau` (n, n)
    and `W_F` (2, 2) process noise per step (SI); `P_F0` the initial force
    covariance (default the paper's Σ_F, 100 mN² each); `F0`; `tau0_scale`.
    """

    Q: Float[Array, "m m"]
    W_tau: Float[Array, "n n"]
    W_F: Float[Array, "2 2"]
    P_F0: Float[Array, "2 2"] = eqx.field(default_factory=lambda: jnp.eye(2) * 1e-4)
    F0: Float[Array, "2"] = eqx.field(default_factory=lambda: jnp.zeros(2))
    tau0_scale: float = 100.0
    solver: ShootingSolver = ShootingSolver()

    def init(self, robot, z0):
        n = robot.num_tendons
        x = jnp.concatenate([jnp.zeros(n), jnp.asarray(self.F0, dtype=float)])
        P = jnp.zeros((n + 2, n + 2)).at[n:, n:].set(self.P_F0)
        return RecursiveEKFState(x, P, jnp.array(False))

    def step(self, robot, state, z):
        n = robot.num_tendons
        # First step: centre the τ prior on the measurement.
        x_prior = jnp.where(state.started, state.x, state.x.at[:n].set(z[3:]))
        P_tau0 = self.tau0_scale * self.Q[3:, 3:]
        P_start = state.P.at[:n, :n].set(P_tau0)
        W = jnp.zeros_like(state.P).at[:n, :n].set(self.W_tau).at[n:, n:].set(self.W_F)
        P_prior = jnp.where(state.started, state.P + W, P_start)
        tau, F = x_prior[:n], x_prior[n:]
        p, J, C, sol = tip_pose_and_jacobians(robot, tau, F, solver=self.solver)
        h = jnp.concatenate([p, tau])
        H = jnp.block([[J, C], [jnp.eye(n), jnp.zeros((n, 2))]])
        S = H @ P_prior @ H.T + self.Q
        K = psd_solve(S, H @ P_prior).T
        x = x_prior + K @ (z - h)
        A = jnp.eye(n + 2) - K @ H
        P = symmetrize(A @ P_prior @ A.T + K @ self.Q @ K.T)
        ok = sol.converged & jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(P))
        new = RecursiveEKFState(x, P, jnp.array(True))
        new = _mask(ok, new, state)
        return new, FilterStep(new.x[n:], jnp.where(ok, new.P[n:, n:], jnp.nan), ok)


def run_filter(filt: AbstractForceFilter, robot: PlanarTendonRobot, zs: Float[Array, "T m"]) -> FilterStep:
    """Run a filter over measurements `zs` (T, m) with `lax.scan`; returns the
    `FilterStep` of every step, stacked along a leading time axis."""
    state = filt.init(robot, zs[0])

    def body(state, z):
        return filt.step(robot, state, z)

    _, steps = jax.lax.scan(body, state, zs)
    return steps
