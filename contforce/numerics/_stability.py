r"""Elastic stability of a rod's equilibrium: the conjugate-point test (Till & Rucker,
*Elastic Stability of Cosserat Rods and Parallel Continuum Robots*, IEEE T-RO 2017).

An equilibrium of a rod clamped at its base ($s = 0$) and loaded conservatively (dead
forces and moments, gravity, tendons of fixed tension) is stable when the second
variation of its energy is positive definite. By Jacobi's condition that holds when
no point of $[0, L)$ is conjugate to the free tip: there is no $\sigma$ at which a
Jacobi field (a solution of the equilibrium equations linearised about the
equilibrium) that meets the tip's linearised boundary condition also has zero
rotation (and translation) at $\sigma$, the field of a rod clamped at $\sigma$.

The fields are the forward-mode tangents of the shooting integration from the base in
the $m$ coordinates $z$ of the base state that are not fixed by the clamp (the base
rotation and the unknown base wrench; the base position drops out, the equations not
depending on position). With $J_r$ the tip residual's Jacobian in $z$ (r × m), the
fields that meet the tip's condition are $z \in \ker J_r$, a basis $Z$ (m × k); with
$K(\sigma)$ the Jacobian of the rotation's tangent coordinates at $\sigma$ (k × m),
$\sigma$ is conjugate where $\det K(\sigma) Z = 0$. The matrix
$M(\sigma) = K(\sigma) Z\,(K(L) Z)^{-1}$ does not depend on the basis $Z$ and is the
identity at the tip; each conjugate point is an eigenvalue of $M$ passing through
zero as σ runs from the tip to the base. The test passes where every eigenvalue of
$M$ keeps a positive real part at every sample (for k ≤ 3 the Routh–Hurwitz
conditions on its characteristic polynomial, no eigen-decomposition): this sees an
odd number of conjugate points (det M < 0) and also the pairs a rod of symmetric
cross-section has (two bending planes buckling at once, det M ≥ 0 with a double
eigenvalue through zero). For the straight column under a compressive dead tip
force $P$, $M$ is $\cos k(L - \sigma)$ in each bending plane, $k = \sqrt{P/EI}$:
unstable from Euler's load $\pi^2 EI / 4L^2$ on.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..core import RESULTS


class ConjugatePointTest(eqx.Module):
    """Check every equilibrium a solver returns for elastic stability (a strategy, the
    solvers' `stability`): the conjugate-point test of Till & Rucker (IEEE T-RO 2017)
    on the Jacobi fields at the base and after every integration step. A solve whose
    equilibrium fails it returns `RESULTS.unstable` (its outputs NaN, as for any
    failed solve), which the filters treat as a failed step.

    The test is exact for conservative loads; the tension a tendon loses at a disc
    (`disc_friction`) is not conservative and enters the fields as a dead drop.
    """


class Stability(eqx.Module):
    r"""The conjugate-point test of one equilibrium (a robot's `stability`).

    **Fields:** `s` (K,) the arc lengths of the samples, base to tip (m);
    `determinants` (K,) $\det M(s)$ there (1 at the tip; negative past an odd number
    of conjugate points); `stable` whether every sample passed; `result` the solve's
    `RESULTS` (`unstable` where the test fails, whatever the solver's `stability`).
    """

    s: Float[Array, " K"]
    determinants: Float[Array, " K"]
    stable: Bool[Array, ""]
    result: RESULTS


def without_gradient(tree):
    """`tree` with every array leaf under `jax.lax.stop_gradient` (other leaves as
    they are): the test's inputs, so that a solve differentiated by the user never
    differentiates its stability check."""
    return jax.tree_util.tree_map(lambda v: jax.lax.stop_gradient(v) if eqx.is_array(v) else v, tree)


def conjugate_point_matrices(J_residual: Float[Array, "r m"], J_kinematic: Float[Array, "K k m"]
                             ) -> Float[Array, "K k k"]:
    r"""$M(\sigma_i) = K(\sigma_i) Z\,(K(\sigma_\text{tip}) Z)^{-1}$ at each sample (the
    last one is the tip's): `J_residual` the tip residual's Jacobian in the base
    coordinates z (r × m), `J_kinematic` the Jacobian of the rotation's tangent
    coordinates at the samples, base to tip (K × k × m, m = r + k)."""
    r, m = J_residual.shape
    k = J_kinematic.shape[1]
    if r + k != m:
        raise ValueError(f"conjugate_point_matrices: {r} residuals and {k} rotation coordinates for {m} unknowns")
    _, _, Vt = jnp.linalg.svd(J_residual, full_matrices=True)
    B = jnp.einsum("Kkm,mj->Kkj", J_kinematic, Vt[r:].T)  # on a basis of the fields that meet the tip's condition
    return jnp.einsum("Kkj,jl->Kkl", B, jnp.linalg.inv(B[-1]))  # B_i B_tip⁻¹


def _right_half_plane(M):
    """Whether every eigenvalue of each (k, k) matrix (k ≤ 3) has a positive real part:
    the Routh–Hurwitz conditions on det(λI + M)."""
    k = M.shape[-1]
    tr = jnp.trace(M, axis1=-2, axis2=-1)
    det = jnp.linalg.det(M) if k > 1 else M[..., 0, 0]
    if k == 1:
        return det > 0
    if k == 2:
        return (tr > 0) & (det > 0)
    if k == 3:
        c2 = sum(M[..., i, i] * M[..., j, j] - M[..., i, j] * M[..., j, i] for i, j in ((0, 1), (0, 2), (1, 2)))
        return (tr > 0) & (det > 0) & (tr * c2 > det)
    raise ValueError(f"the conjugate-point test takes at most 3 rotation coordinates, got {k}")


def is_stable(M: Float[Array, "K k k"]) -> Array:
    """Whether the matrices of `conjugate_point_matrices` pass the test at every sample
    (and are finite)."""
    return jnp.all(_right_half_plane(M)) & jnp.all(jnp.isfinite(M))


def determinants(M: Float[Array, "K k k"]) -> Float[Array, " K"]:
    """det M at each sample."""
    return M[:, 0, 0] if M.shape[-1] == 1 else jnp.linalg.det(M)


def unstable_where(result: RESULTS, M: Float[Array, "K k k"]) -> RESULTS:
    """`result`, or `RESULTS.unstable` where it is successful but the matrices of
    `conjugate_point_matrices` fail the test."""
    return RESULTS.where((result == RESULTS.successful) & ~is_stable(M), RESULTS.unstable, result)
