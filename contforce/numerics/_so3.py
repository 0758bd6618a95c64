"""Small 3-D linear algebra written out in elementwise operations and small
reductions: no matrix-product library calls, which XLA cannot fuse on a CPU, so a
whole Runge--Kutta stage of a rod compiles to a few fused loops, batched over `vmap`
lanes. Every function broadcasts over leading axes."""

import jax.numpy as jnp


def mat_vec(M, x):
    """M x for (..., 3, 3) and (..., 3)."""
    return jnp.sum(M * x[..., None, :], axis=-1)


def mat_t_vec(M, x):
    """Mᵀ x for (..., 3, 3) and (..., 3)."""
    return jnp.sum(M * x[..., :, None], axis=-2)


def mat_mat(A, B):
    """A B for (..., 3, 3) matrices."""
    return jnp.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)


def cross(a, b):
    """a × b along the last axis."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return jnp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def hat(w):
    """The skew matrix of a 3-vector, `hat(w) @ x == cross(w, x)`."""
    z = jnp.zeros_like(w[..., 0])
    w0, w1, w2 = w[..., 0], w[..., 1], w[..., 2]
    return jnp.stack([
        jnp.stack([z, -w2, w1], axis=-1),
        jnp.stack([w2, z, -w0], axis=-1),
        jnp.stack([-w1, w0, z], axis=-1),
    ], axis=-2)


def vee(W):
    """The 3-vector of the skew part of a 3×3 matrix (the inverse of `hat` on skew
    matrices)."""
    return 0.5 * jnp.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0],
                            W[..., 1, 0] - W[..., 0, 1]], axis=-1)


def inv3(M):
    """The inverse of one 3×3 matrix: its rows' cross products over the determinant."""
    cof = jnp.stack([cross(M[1], M[2]), cross(M[2], M[0]), cross(M[0], M[1])])
    return cof.T / jnp.sum(M[0] * cof[0])
