r"""Linearised uncertainty propagation through the model (paper eqs. 12 and 14) and
the geometry of Gaussian uncertainty ellipses."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..core import check_covariance, symmetrize
from ..core import check_model
from ..core import RESULTS


def _linearize_or_raise(model, tau, F):
    check_model(model)
    lin = model.linearize(jnp.asarray(tau, dtype=float), jnp.asarray(F, dtype=float))
    return lin.result.error_if(lin, lin.result != RESULTS.successful)


def pose_from_actuation_uncertainty(
    robot, mu_tau: ArrayLike, Sigma_tau: ArrayLike, F: ArrayLike | None = None
) -> tuple[Float[Array, " size"], Float[Array, "dim dim"]]:
    r"""Paper eq. 12: for $\tau \sim N(\mu_\tau, \Sigma_\tau)$ and a known force (default
    zero), $\mu_p = g(\mu_\tau, F)$ and $\Sigma_p = J \Sigma_\tau J^\top$ (SI units; the
    covariance in the output's tangent space). Raises if the model solve fails."""
    check_covariance("Sigma_tau", Sigma_tau, robot.num_actuators)
    F = jnp.zeros(robot.load_dim) if F is None else F
    lin = _linearize_or_raise(robot, mu_tau, F)
    return lin.value, symmetrize(lin.J @ jnp.asarray(Sigma_tau) @ lin.J.T)


def pose_from_force_uncertainty(
    robot, tau: ArrayLike, mu_F: ArrayLike, Sigma_F: ArrayLike
) -> tuple[Float[Array, " size"], Float[Array, "dim dim"]]:
    r"""Paper eq. 14: for $F \sim N(\mu_F, \Sigma_F)$ and known actuation,
    $\mu_p = g(\tau, \mu_F)$ and $\Sigma_p = C \Sigma_F C^\top$ (SI units; the covariance
    in the output's tangent space). Raises if the model solve fails."""
    check_covariance("Sigma_F", Sigma_F, robot.load_dim)
    lin = _linearize_or_raise(robot, tau, mu_F)
    return lin.value, symmetrize(lin.C @ jnp.asarray(Sigma_F) @ lin.C.T)


def ellipse(
    cov: ArrayLike, k: float = 1.0, center: ArrayLike = (0.0, 0.0), num_points: int = 100
) -> tuple[Float[Array, "2"], Float[Array, ""], Float[Array, "num_points 2"]]:
    r"""The $k\sigma$ ellipse of a 2×2 covariance (for 3×3 or larger, its leading 2×2
    block, e.g. the position block of a pose covariance).

    The principal axes are the eigenvectors of the covariance and the semi-axis
    lengths $k\sqrt{\lambda_i}$ (paper §II-B).

    **Returns:** `(semi_axes, angle, polyline)`: semi-axis lengths (major first), the
    major axis' angle from the x axis (rad, in (−π/2, π/2]), and `num_points` points
    of the closed curve around `center`.
    """
    cov = symmetrize(jnp.asarray(cov, dtype=float)[:2, :2])
    eigvals, eigvecs = jnp.linalg.eigh(cov)
    eigvals = jnp.clip(eigvals[::-1], 0.0)
    eigvecs = eigvecs[:, ::-1]
    semi_axes = k * jnp.sqrt(eigvals)
    major = eigvecs[:, 0]
    angle = jnp.arctan2(major[1], major[0])
    angle = jnp.where(angle > jnp.pi / 2, angle - jnp.pi, angle)
    angle = jnp.where(angle <= -jnp.pi / 2, angle + jnp.pi, angle)
    t = jnp.linspace(0.0, 2 * jnp.pi, num_points)
    circle = jnp.stack([jnp.cos(t), jnp.sin(t)], axis=-1)
    polyline = jnp.asarray(center, dtype=float)[None] + (circle * semi_axes[None]) @ eigvecs.T
    return semi_axes, angle, polyline
