r"""The paper's EKF (Rucker & Webster 2011, §III, eqs. 19–20), kept exact, on any model."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..core import check_covariance, check_vector, psd_solve, symmetrize
from ..core import check_model
from ..core import RESULTS, with_finite_check
from ._base import AbstractForceFilter, FilterStep, as_matrix, as_vector, mask, report


def paper_ekf_step(
    model,
    z: Float[Array, " m"],
    F_prev: Float[Array, " d"],
    Q: Float[Array, "mt mt"],
    Sigma_F: Float[Array, "d d"],
) -> tuple[Float[Array, " m+d"], Float[Array, "mt+d mt+d"], RESULTS]:
    """`paper_ekf_update` without input checks, also returning the status of the
    step (the model solve's `RESULTS`, or `nonfinite`). For use inside jit/vmap/scan
    (Monte Carlo)."""
    space = model.measurement_space
    m, d = space.dim, model.load_dim
    _, z_tau = model.split_measurement(z)
    lin = model.linearize(z_tau, F_prev)
    h_bar = model.measurement(lin.value, z_tau)  # H μ̄: the predicted measurement
    # In the measurement's tangent space at h̄ (μ̄'s pose coordinates are 0 there):
    # x = [δp, τ, F], G = [[0, J, C], [0, I]], H = [I_m 0].
    Sigma_i = jnp.zeros((m + d, m + d)).at[:m, :m].set(Q).at[m:, m:].set(Sigma_F)
    k = m - model.num_actuators
    G = jnp.zeros((m + d, m + d))
    G = G.at[:k, k:m].set(lin.J).at[:k, m:].set(lin.C).at[k:, k:].set(jnp.eye(m + d - k))
    Sigma_bar = symmetrize(G @ Sigma_i @ G.T)
    H = jnp.eye(m, m + d)
    S = H @ Sigma_bar @ H.T + Q
    K = psd_solve(S, H @ Sigma_bar).T  # Σ̄ Hᵀ S⁻¹ (S and Σ̄ symmetric)
    delta = K @ space.residual(z, h_bar)
    mean = jnp.concatenate([space.retract(h_bar, delta[:m]), F_prev + delta[m:]])
    cov = symmetrize((jnp.eye(m + d) - K @ H) @ Sigma_bar)
    return mean, cov, with_finite_check(lin.result, mean, cov)


@eqx.filter_jit
def _paper_ekf_update_jit(model, z, F_prev, Q, Sigma_F):
    mean, cov, result = paper_ekf_step(model, z, F_prev, Q, Sigma_F)
    return result.error_if((mean, cov), result != RESULTS.successful)


def paper_ekf_update(
    robot,
    z: ArrayLike,
    F_prev: ArrayLike,
    Q: ArrayLike,
    Sigma_F: ArrayLike,
) -> tuple[Float[Array, " m+d"], Float[Array, "mt+d mt+d"]]:
    r"""One step of the paper's EKF (eqs. 19–20), exactly as the paper writes it.

    State $x = [p, \tau, F]$ (7 for the planar robot), measurement
    $z = [p_{meas}, \tau_{meas}] = Hx + v$, $H = [I_5\; 0]$, $v \sim N(0, Q)$. Given
    $z_t$ and the previous force estimate $\hat F$:

    $$\mu_i = [z_p; z_\tau; \hat F],\qquad \Sigma_i = \mathrm{blkdiag}(Q, \Sigma_F)$$
    $$\bar\mu = [g(z_\tau, \hat F); z_\tau; \hat F],\qquad
      G = \begin{bmatrix} 0_{3\times3} & J & C \\ 0_{4\times3} & I_4 \end{bmatrix}$$
    $$\bar\Sigma = G\Sigma_i G^\top,\quad K = \bar\Sigma H^\top(H\bar\Sigma H^\top + Q)^{-1}$$
    $$\mu_t = \bar\mu + K(z_t - H\bar\mu),\qquad \Sigma_t = (I - KH)\bar\Sigma$$

    with J and C at $(z_\tau, \hat F)$ by `jax.jacfwd`. Note what this does: $\Sigma_F$
    is a fixed input covariance every step (the posterior force covariance is not
    carried over), and the τ measurement is used both as the input mean and in the
    update. The gain uses a Cholesky solve; the covariance is symmetrised.

    On any model (`cf.AbstractForceModel`) the same equations hold in the
    measurement's tangent space: $z_t - H\bar\mu$ is the model's residual
    $z_t \ominus H\bar\mu$ and $\mu_t$'s pose part is $g(z_\tau, \hat F) \oplus \delta p$
    (for the planar robot exactly the formulas above).

    **Arguments:** `robot` (any model); `z` (m,) SI; `F_prev` (d,) N; `Q` and
    `Sigma_F` SI covariances (positive definite, in the measurement's tangent space).

    **Returns:** `(mean, cov)`, (7,) and (7, 7) for the planar robot. Raises, naming
    the reason (the solver's `RESULTS` message: Newton ran out of steps, a non-finite
    value, …), if the step fails.

    Each call checks its inputs in Python and passes the robot through
    `equinox.filter_jit`, which costs more than the step itself. In a real-time loop,
    jit the unchecked step once with everything but the measurement closed over,
    `step = jax.jit(lambda z, F: paper_ekf_step(robot, z, F, Q, Sigma_F)[:2])`, or a
    filter's `step` (`PaperEKF`).
    """
    check_model(robot, "robot")
    space = robot.measurement_space
    check_vector("z", z, space.size)
    check_vector("F_prev", F_prev, robot.load_dim)
    check_covariance("Q", Q, space.dim)
    check_covariance("Sigma_F", Sigma_F, robot.load_dim)
    f = lambda a: jnp.asarray(a, dtype=float)  # noqa: E731
    return _paper_ekf_update_jit(robot, f(z), f(F_prev), f(Q), f(Sigma_F))


class PaperEKF(AbstractForceFilter):
    r"""The paper's filter (eqs. 19–20, see `paper_ekf_update`): each step re-linearises
    at $(z_\tau, \hat F_{t-1})$ with the fixed input covariance $\Sigma_F$ (a (d, d)
    matrix, or a variance per axis); only the force mean is carried over."""

    Q: Float[Array, "m m"]
    Sigma_F: Float[Array, "d d"] | float
    F0: Float[Array, " d"] | float = 0.0

    def init(self, model, z0):
        del z0
        return as_vector(self.F0, model.load_dim)

    def step(self, model, F_prev, z):
        d = model.load_dim
        mean, cov, result = paper_ekf_step(model, z, F_prev, self.Q, as_matrix(self.Sigma_F, d))
        step = report(result, mean[-d:], cov[-d:, -d:])
        F_new = mask(step.ok, step.F_mean, F_prev)
        return F_new, FilterStep(F_new, step.F_cov, step.result)
