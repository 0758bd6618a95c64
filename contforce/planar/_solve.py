"""Solving the planar rod: the shooting core on u(0), the tip pose, and exact J and C
by `jax.jacfwd` through it."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax
import jax.lax as lax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..core import RESULTS
from ..numerics import ShootingParams, ShootingProblem, Stability, call_with_throw, conjugate_point_matrices
from ..numerics import determinants, is_stable, unstable_where, without_gradient
from ..numerics import mask_failed, shoot, shooting_result
from ._rod import initial_guess, integrate_rod, rotation_arc_lengths, rotation_path
from ._solver import ShootingSolver

if TYPE_CHECKING:
    from ._robot import PlanarTendonRobot


class RodSolution(eqx.Module):
    """The result of `solve_rod`.

    **Fields:**

    - `tip_pose`: `[x, y, θ]` at s = L (m, m, rad).
    - `u0`: the base curvature u(0) (1/m) found by the shooting method (use it as a
        warm start for a nearby solve).
    - `residual`: the tip boundary-condition residual u(L⁺) − M/EI (1/m).
    - `result`: a `contforce.RESULTS` member; `RESULTS.successful` when converged.
    - `num_steps`: the number of Newton iterations taken.
    - `s`, `curve`: the backbone sampled for plotting, `s` (m) of shape `(K,)` and
        `curve` of shape `(K, 4)` with columns `[x, y, θ, u]`; None unless
        `curve_points` was given. Points at a tendon termination appear twice (either
        side of the curvature jump).
    """

    tip_pose: Float[Array, "3"]
    u0: Float[Array, ""]
    residual: Float[Array, ""]
    result: RESULTS
    num_steps: Int[Array, ""]
    s: Float[Array, " K"] | None = None
    curve: Float[Array, "K 4"] | None = None

    @property
    def converged(self) -> Bool[Array, ""]:
        """True where the solve succeeded."""
        return self.result == RESULTS.successful


def _check_inputs(robot: PlanarTendonRobot, tau, F, moment):
    tau = jnp.asarray(tau)
    F = jnp.asarray(F)
    moment = jnp.asarray(moment)
    if tau.shape != (robot.num_tendons,):
        raise ValueError(
            f"tau must have shape ({robot.num_tendons},) (one tendon moment per tendon, N m), "
            f"got shape {tau.shape}; use jax.vmap for batches"
        )
    if F.shape != (2,):
        raise ValueError(
            f"F must have shape (2,) ([Fx, Fy] in N), got shape {F.shape}; use jax.vmap for batches"
        )
    if moment.shape != ():
        raise ValueError(f"moment must be a scalar (N m), got shape {moment.shape}")
    dtype = jnp.result_type(float)
    return tau.astype(dtype), F.astype(dtype), moment.astype(dtype)


def without_solver(robot):
    """The robot without its `solver` field: the solver is a strategy, not a
    differentiable parameter, so it travels as the custom JVPs' non-differentiable
    argument and the robot's arrays as their primals."""
    return eqx.tree_at(lambda r: r.solver, robot, None, is_leaf=lambda x: x is None)


@eqx.filter_jit
def solve_rod(
    robot: PlanarTendonRobot,
    tau: ArrayLike,
    F: ArrayLike,
    *,
    moment: ArrayLike = 0.0,
    u0: ArrayLike | None = None,
    solver: ShootingSolver | None = None,
    throw: bool = False,
    curve_points: int | None = None,
) -> RodSolution:
    """Solve the rod's boundary-value problem by shooting on u(0).

    **Arguments:**

    - `robot`: a `PlanarTendonRobot`.
    - `tau`: tendon moments `(n,)` (N m).
    - `F`: tip force `[Fx, Fy]` (N), in the base frame.
    - `moment`: tip moment M (N m), default 0.
    - `u0`: a warm start for the base curvature (1/m); default: the linearised guess.
    - `solver`: a `ShootingSolver`; default the robot's own (`robot.solver`).
    - `throw`: if True, raise a runtime error (also inside jit) when the solve fails.
        With the default False nothing raises; read `result`.
    - `curve_points`: if given, also sample the backbone at this many points per segment.

    **Returns:** a `RodSolution`. Its `tip_pose` is NaN whenever `result` is not
    `RESULTS.successful`, so a failed solve can never pass for a valid pose.
    """
    tau, F, moment = _check_inputs(robot, tau, F, moment)
    if solver is None:
        solver = robot.solver
    robot = without_solver(robot)
    if u0 is None:
        guess = lax.stop_gradient(initial_guess(robot, tau, F, moment))
    else:
        guess = jnp.asarray(u0, dtype=tau.dtype)
        if guess.shape != ():
            raise ValueError(f"u0 must be a scalar (1/m), got shape {guess.shape}")
    shot = shoot(_problem(solver), ShootingParams(jnp.concatenate([tau, F]), (robot, moment)), guess)
    ok = shot.ok
    curves = None
    if curve_points is not None:
        _, _, curve_ok, curves = integrate_rod(shot.value, robot, tau, F, moment, solver, curve_points)
        ok = ok & curve_ok
    result = shooting_result(shot.root_result, ok, shot.outputs, shot.value, shot.residual)
    if solver.stability is not None:
        result = unstable_where(result, _stability_matrices(robot, tau, F, moment, solver, shot.value))
    pose = mask_failed(result, shot.outputs)
    if throw:
        pose = result.error_if(pose, result != RESULTS.successful)
    s, curve = (None, None) if curves is None else curves
    return RodSolution(
        tip_pose=pose,
        u0=shot.value,
        residual=shot.residual,
        result=result,
        num_steps=shot.num_steps,
        s=s,
        curve=curve,
    )


def _stability_matrices(robot, tau, F, moment, solver, u0):
    """The conjugate-point test's matrices at `rotation_arc_lengths` for the
    equilibrium of base curvature `u0` (Jacobi fields in the base angle and curvature)."""
    robot, tau, F, moment, u0 = without_gradient((robot, tau, F, moment, u0))
    z = jnp.stack([jnp.zeros_like(u0), u0])
    J_r, J_k = jax.jacfwd(lambda z_: rotation_path(z_, robot, tau, F, moment, solver))(z)
    return conjugate_point_matrices(J_r[None], J_k[:, None, :])


@eqx.filter_jit
def stability(robot: PlanarTendonRobot, tau: ArrayLike, F: ArrayLike, *, moment: ArrayLike = 0.0,
              u0: ArrayLike | None = None) -> Stability:
    """The elastic stability of the equilibrium `solve_rod` finds at (τ, F): the
    conjugate-point test (`cf.ConjugatePointTest`) at the base and after every
    integration step, whatever the robot's `solver.stability`. A straight rod under a
    compressive tip force P has determinants cos k(L − s), k² = P/EI."""
    tau, F, moment = _check_inputs(robot, tau, F, moment)
    solver = eqx.tree_at(lambda s: s.stability, robot.solver, None, is_leaf=lambda x: x is None)
    sol = solve_rod(robot, tau, F, moment=moment, u0=u0, solver=solver)  # the test once, below
    M = _stability_matrices(without_solver(robot), tau, F, moment, solver, sol.u0)
    s = rotation_arc_lengths(robot, solver)
    return Stability(s, determinants(M), is_stable(M), unstable_where(sol.result, M))


def _shoot(u0, params: ShootingParams, config):
    """The shooting core's view of the rod: `((residual, pose), ok)` from u(0)."""
    solver, adjoint = config
    robot, moment = params.slow
    n = robot.num_tendons
    tau, F = params.fast[:n], params.fast[n:]
    residual, pose, ok, _ = integrate_rod(u0, robot, tau, F, moment, solver, adjoint=adjoint)
    return (residual, pose), ok


def _problem(solver: ShootingSolver) -> ShootingProblem:
    """Newton integrates under `newton_adjoint`; the solution at the root and its
    derivatives under `ode_adjoint`; Newton's slope is exact."""
    newton = (solver, solver.newton_adjoint)
    return ShootingProblem(
        integrate=_shoot,
        config=(solver, solver.ode_adjoint),
        newton_config=newton,
        slope_config=newton,
        root_finder=solver.root_finder,
        max_steps=solver.max_newton_steps,
    )


def tip_pose(
    robot: PlanarTendonRobot, tau: ArrayLike, F: ArrayLike, *, throw: bool = True, **kwargs: Any
) -> Float[Array, "3"]:
    """The tip pose `p = g(τ, F) = [x, y, θ]` (m, m, rad); jit/vmap/grad compatible.

    By default (`throw=True`) a solve that does not converge raises a runtime error
    naming the reason, also inside `jax.jit`. With `throw=False` it returns NaN instead
    (never a wrong number); use `solve_rod` to get the status. Other keyword arguments
    (`moment`, `u0`, `solver`) are those of `solve_rod`.
    """
    sol = call_with_throw(solve_rod, robot, tau, F, throw=throw, result_of=_result, **kwargs)
    return sol.tip_pose


@eqx.filter_jit
def tip_pose_and_jacobians(
    robot: PlanarTendonRobot,
    tau: ArrayLike,
    F: ArrayLike,
    *,
    throw: bool = False,
    **kwargs: Any,
) -> tuple[Float[Array, "3"], Float[Array, "3 n"], Float[Array, "3 2"], RodSolution]:
    """`(p, J, C, solution)`: the tip pose, `J = ∂p/∂τ` (3×n), `C = ∂p/∂F` (3×2) and the
    `RodSolution` (status, u0), from one forward-mode pass (`jax.jacfwd` through the
    solver, with the implicit function theorem at the root). Never raises unless
    `throw=True`; on failure every output is NaN and `solution.result` says why."""
    tau, F, _ = _check_inputs(robot, tau, F, kwargs.get("moment", 0.0))

    def pose(tau_, F_):
        sol = solve_rod(robot, tau_, F_, throw=throw, **kwargs)
        return sol.tip_pose, sol

    (J, C), sol = jax.jacfwd(pose, argnums=(0, 1), has_aux=True)(tau, F)
    return sol.tip_pose, J, C, sol


def jacobians(
    robot: PlanarTendonRobot, tau: ArrayLike, F: ArrayLike, *, throw: bool = True, **kwargs: Any
) -> tuple[Float[Array, "3 n"], Float[Array, "3 2"]]:
    """`J = ∂p/∂τ` (3×n, m or rad per N m) and `C = ∂p/∂F` (3×2, m or rad per N), by
    `jax.jacfwd` through the shooting solver (never finite differences). Raises on a
    failed solve unless `throw=False` (then NaN)."""
    _, J, C, _ = call_with_throw(tip_pose_and_jacobians, robot, tau, F, throw=throw,
                                 result_of=lambda out: out[-1].result, **kwargs)
    return J, C


def _result(sol):
    return sol.result
