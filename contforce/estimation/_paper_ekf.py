r"""The paper's EKF step (Rucker & Webster 2011, §III, eqs. 19–20), kept exact."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._linalg import check_covariance, check_vector, psd_solve, symmetrize
from .._results import RESULTS
from ..mechanics import PlanarTendonRobot, ShootingSolver


def paper_ekf_step(
    robot: PlanarTendonRobot,
    z: Float[Array, "5"],
    F_prev: Float[Array, "2"],
    Q: Float[Array, "5 5"],
    Sigma_F: Float[Array, "2 2"],
    *,
    solver: ShootingSolver = ShootingSolver(),
) -> tuple[Float[Array, "7"], Float[Array, "7 7"], RESULTS]:
    """`paper_ekf_update` without input checks, also returning the solver status.
    For use inside jit/vmap/scan (Monte Carlo)."""
    n = robot.num_tendons
    m = 3 + n  # measurement size
    z_p, z_tau = z[:3], z[3:]
    p_bar, J, C, ok = robot.linearize(z_tau, F_prev, solver=solver)
    mu_bar = jnp.concatenate([p_bar, z_tau, F_prev])
    Sigma_i = jnp.zeros((m + 2, m + 2)).at[:m, :m].set(Q).at[m:, m:].set(Sigma_F)
    G = jnp.zeros((m + 2, m + 2))
    G = G.at[:3, 3:m].set(J).at[:3, m:].set(C).at[3:, 3:].set(jnp.eye(n + 2))
    Sigma_bar = symmetrize(G @ Sigma_i @ G.T)
    H = jnp.eye(m, m + 2)
    S = H @ Sigma_bar @ H.T + Q
    K = psd_solve(S, H @ Sigma_bar).T  # Σ̄ Hᵀ S⁻¹ (S and Σ̄ symmetric)
    mean = mu_bar + K @ (z - H @ mu_bar)
    cov = symmetrize((jnp.eye(m + 2) - K @ H) @ Sigma_bar)
    return mean, cov, RESULTS.where(ok, RESULTS.successful, RESULTS.nonfinite)


@eqx.filter_jit
def _paper_ekf_update_jit(robot, z, F_prev, Q, Sigma_F, solver):
    mean, cov, result = paper_ekf_step(robot, z, F_prev, Q, Sigma_F, solver=solver)
    return result.error_if((mean, cov), result != RESULTS.successful)


def paper_ekf_update(
    robot: PlanarTendonRobot,
    z: ArrayLike,
    F_prev: ArrayLike,
    Q: ArrayLike,
    Sigma_F: ArrayLike,
    *,
    solver: ShootingSolver = ShootingSolver(),
) -> tuple[Float[Array, "7"], Float[Array, "7 7"]]:
    r"""One step of the paper's EKF (eqs. 19–20), exactly as the paper writes it.

    State $x = [p, \tau, F]$ (7), measurement $z = [p_{meas}, \tau_{meas}] = Hx + v$,
    $H = [I_5\; 0]$, $v \sim N(0, Q)$. Given $z_t$ and the previous force estimate
    $\hat F$:

    $$\mu_i = [z_p; z_\tau; \hat F],\qquad \Sigma_i = \mathrm{blkdiag}(Q, \Sigma_F)$$
    $$\bar\mu = [g(z_\tau, \hat F); z_\tau; \hat F],\qquad
      G = \begin{bmatrix} 0_{3\times3} & J & C \\ 0_{4\times3} & I_4 \end{bmatrix}$$
    $$\bar\Sigma = G\Sigma_i G^\top,\quad K = \bar\Sigma H^\top(H\bar\Sigma H^\top + Q)^{-1}$$
    $$\mu_t = \bar\mu + K(z_t - H\bar\mu),\qquad \Sigma_t = (I - KH)\bar\Sigma$$

    with J and C at $(z_\tau, \hat F)$ by `jax.jacfwd`. Note what this does: $\Sigma_F$
    is a fixed input covariance every step (the posterior force covariance is not
    carried over), and the τ measurement is used both as the input mean and in the
    update. The gain uses a Cholesky solve; the covariance is symmetrised.

    **Arguments:** `robot`; `z` (5,) SI; `F_prev` (2,) N; `Q` (5, 5) and `Sigma_F`
    (2, 2) SI covariances (positive definite); `solver` a `ShootingSolver`.

    **Returns:** `(mean, cov)`, (7,) and (7, 7). Raises if the model solve fails.

    Each call checks its inputs in Python and passes the robot and solver through
    `equinox.filter_jit`, which costs more than the step itself. In a real-time loop,
    jit the unchecked step once with everything but the measurement closed over,
    `step = jax.jit(lambda z, F: paper_ekf_step(robot, z, F, Q, Sigma_F)[:2])`, or a
    filter's `step` (`PaperEKF`); see `benchmarks/bench_latency.py`.
    """
    n = robot.num_tendons
    check_vector("z", z, 3 + n)
    check_vector("F_prev", F_prev, 2)
    check_covariance("Q", Q, 3 + n)
    check_covariance("Sigma_F", Sigma_F, 2)
    f = lambda a: jnp.asarray(a, dtype=float)  # noqa: E731
    return _paper_ekf_update_jit(robot, f(z), f(F_prev), f(Q), f(Sigma_F), solver)
