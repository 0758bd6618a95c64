"""Small, numerically careful linear-algebra helpers for Gaussian updates."""

import jax.scipy.linalg as jsl


def symmetrize(A):
    """(A + Aᵀ)/2."""
    return 0.5 * (A + A.T)


def psd_solve(S, B):
    """S⁻¹ B for a symmetric positive-definite S, by a Cholesky factorisation."""
    factor = jsl.cho_factor(symmetrize(S), lower=True)
    return jsl.cho_solve(factor, B)
