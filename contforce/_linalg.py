"""Small, numerically careful linear-algebra helpers for Gaussian updates."""

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np


def symmetrize(A):
    """(A + Aᵀ)/2."""
    return 0.5 * (A + A.T)


def psd_solve(S, B):
    """S⁻¹ B for a symmetric positive-definite S, by a Cholesky factorisation."""
    factor = jsl.cho_factor(symmetrize(S), lower=True)
    return jsl.cho_solve(factor, B)


def check_covariance(name: str, cov, size: int) -> None:
    """Raise a ValueError naming `name` if a concrete `cov` is not a symmetric
    positive-definite `size`×`size` matrix. Traced values are not checked."""
    if isinstance(cov, jax.core.Tracer):
        return
    arr = np.asarray(cov, dtype=float)
    if arr.shape != (size, size):
        raise ValueError(f"{name} must be a {size}x{size} covariance matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got NaN or inf entries")
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=1e-300):
        raise ValueError(f"{name} must be symmetric")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite") from None


def check_vector(name: str, x, size: int) -> None:
    if isinstance(x, jax.core.Tracer):
        shape = jnp.shape(x)
    else:
        shape = np.shape(x)
    if tuple(shape) != (size,):
        raise ValueError(f"{name} must have shape ({size},), got shape {tuple(shape)}")
