"""Checks of concrete values: every one returns quietly on a traced value (inside
jit, vmap or autodiff nothing can be checked) and raises a `ValueError` naming what
is wrong otherwise."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(*trees) -> bool:
    """Whether no array in `trees` is a JAX tracer: an eager call, outside jit, vmap
    and autodiff."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


def concrete(x) -> np.ndarray | None:
    """`x` as a float NumPy array, or None if it is a tracer (or not numeric)."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return None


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
    """Raise a ValueError naming `name` unless `x` has shape `(size,)` (checked on
    traced values too: shapes are static)."""
    shape = jnp.shape(x) if isinstance(x, jax.core.Tracer) else np.shape(x)
    if tuple(shape) != (size,):
        raise ValueError(f"{name} must have shape ({size},), got shape {tuple(shape)}")
