r"""The shooting solver: a jit-compiled diffrax integration of the rod's segments
inside an optimistix root find on the unknown base curvature $u(0)$.

Design (see also the README):

- The rod ODE is integrated in the state $[x, y, \theta, \cos\theta, \sin\theta, u]$,
  whose vector field is polynomial (no transcendental functions per stage); the
  redundant $\cos\theta, \sin\theta$ are exact for the exact flow and carry the same
  truncation error as the rest of the state.
- Each segment between tendon terminations is integrated over a normalised arc
  length $\sigma \in [0, 1]$ with $ds = \ell\,d\sigma$, so that the integration
  interval is static even when the robot's length is a traced parameter.
- The ODE solver is a fixed-step, stage-unrolled explicit Runge--Kutta method
  (`UnrolledRungeKutta`, Tsit5 by default) under `FixedStepAdjoint`, which runs the
  fixed number of steps as one `lax.scan` and so supports both forward- and
  reverse-mode autodiff (and their compositions) at the cost of a plain loop.
- The root find is optimistix's Newton. Its iterations integrate under the
  forward-only `diffrax.ForwardMode` (Newton only linearises in u(0)), and a custom
  JVP on the residual gives Newton its value and slope from one integration.
- The derivative at the root is the implicit function theorem, in a custom JVP
  (`_solve_at_root`) that needs one integration whatever the number of tangent
  directions: forward mode in the parameters of a function whose value already
  carries the slopes in u(0). Derivatives never unroll the Newton iterations, and
  `jax.jacfwd` and `jax.grad` work to any order.
- Newton starts from the exact moment balance about the base,
  $EI\,u(0) = \sum_k \tau_k + M + x_L F_y - y_L F_x$, evaluated at the unloaded
  (piecewise-constant-curvature) tip $(x_L, y_L)$: a first-order-accurate guess in $F$.
"""

from __future__ import annotations

import functools as ft
from typing import TYPE_CHECKING, Any

import diffrax as dfx
import equinox as eqx
import jax
import jax.lax as lax
import jax.numpy as jnp
import optimistix as optx
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._results import RESULTS, is_concrete, raise_if_failed
from ._integrator import FixedStepAdjoint, UnrolledRungeKutta, fixed_step_solve
if TYPE_CHECKING:
    from ._robot import PlanarTendonRobot


class ShootingSolver(eqx.Module):
    """Settings of the shooting solver (a strategy object, passed as `solver=`).

    **Arguments:**

    - `ode_solver`: the diffrax solver for each segment (fixed step). Default: the
        stage-unrolled Tsit5 tableau.
    - `steps_per_segment`: fixed number of steps per segment. The default, 12, keeps
        the tip-pose error below 1e-10 m for the paper's robot with |τ| ≤ 20 mN m and
        |F| ≤ 50 mN (measured against a SciPy DOP853 solution at rtol 1e-13 in
        `tests/test_shooting.py`).
    - `root_finder`: the optimistix root finder on u(0). Default
        `optimistix.Newton(rtol=1e-10, atol=1e-10)`.
    - `max_newton_steps`: the most Newton iterations before reporting
        `RESULTS.newton_max_steps_reached`.
    - `newton_adjoint`: the diffrax adjoint of the integrations inside the Newton
        iterations. These are never differentiated by the user (the root's derivative
        comes from the implicit function theorem), only linearised in u(0) by Newton.
        Default `FixedStepAdjoint()`; `diffrax.ForwardMode()` also works.
    - `ode_adjoint`: the diffrax adjoint of every integration that user-level autodiff
        sees: the integration at the root, with the implicit function theorem's
        tangents. `FixedStepAdjoint()` (default) supports `jax.jacfwd`, `jax.grad` and
        their compositions (e.g. `jax.grad` of a function of J and C);
        `diffrax.DirectAdjoint()` does too, several times slower;
        `diffrax.ForwardMode()` supports forward mode only.

    Under `FixedStepAdjoint` an integration is not a `diffrax.diffeqsolve` call but the
    same steps of `ode_solver` through diffrax's manual-stepping API
    (`fixed_step_solve`), all segments in one `lax.scan`: the same numbers, and about
    three times less to trace and compile (a filter's Monte Carlo compiles in seconds
    instead of half a minute). Other adjoints, and the sampled backbone
    (`curve_points`), go through `diffeqsolve`.
    """

    ode_solver: dfx.AbstractSolver = UnrolledRungeKutta()
    steps_per_segment: int = eqx.field(static=True, default=12)
    root_finder: optx.AbstractRootFinder = optx.Newton(rtol=1e-10, atol=1e-10)
    max_newton_steps: int = eqx.field(static=True, default=20)
    newton_adjoint: dfx.AbstractAdjoint = FixedStepAdjoint()
    ode_adjoint: dfx.AbstractAdjoint = FixedStepAdjoint()

    def __check_init__(self):
        if self.steps_per_segment < 1:
            raise ValueError("ShootingSolver: steps_per_segment must be >= 1")
        if self.max_newton_steps < 1:
            raise ValueError("ShootingSolver: max_newton_steps must be >= 1")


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


# --------------------------------------------------------------------------------------
# The rod ODE and its integration
# --------------------------------------------------------------------------------------


def _vector_field(sigma, state, args):
    """d/dσ of the state `(x, y, θ, cosθ, sinθ, u)` on a segment of length `ell`
    (σ ∈ [0, 1]).

    The internal force is the tip force n = F (no distributed load); a distributed
    load would enter here as n(s) = F + ∫_s^L f.
    """
    del sigma
    ell, EI, F = args
    _, _, _, c, s, u = state
    return (ell * c, ell * s, ell * u, -ell * s * u, ell * c * u, ell * (F[0] * s - F[1] * c) / EI)


_TERM = dfx.ODETerm(_vector_field)


@eqx.filter_jit
def _integrate_segment(ode_solver, steps, state, args, jump):
    """One segment under `fixed_step_solve`, then the curvature jump where its tendon
    ends. Jitted so that its program is traced once and reused by every segment (and
    its transformations, JVP and batching, are cached the same way): the segments stay
    separate loops, which XLA runs about 1.5x faster than one loop over segments."""
    state, ok = fixed_step_solve(ode_solver, _TERM, state, args, steps)
    return (*state[:5], state[5] - jump), ok


def _integrate(
    u0: Array,
    robot: PlanarTendonRobot,
    tau: Array,
    F: Array,
    moment: Array,
    solver: ShootingSolver,
    curve_points: int | None = None,
    adjoint: dfx.AbstractAdjoint | None = None,
):
    """Integrate the rod from the base with base curvature `u0`.

    Returns `(residual, pose, ok, curves)`: the tip residual u(L⁺) − M/EI, the tip pose,
    whether every segment's integration succeeded, and (if asked) the sampled curve.

    Under `FixedStepAdjoint` (the default) and without a sampled curve each segment is
    `fixed_step_solve` (`_integrate_segment`); any other adjoint, or a sampled curve,
    runs `diffrax.diffeqsolve` per segment.
    """
    EI = robot.EI
    adjoint = solver.ode_adjoint if adjoint is None else adjoint
    zero, one = jnp.zeros_like(u0), jnp.ones_like(u0)
    state = (zero, zero, zero, one, zero, u0)
    segments = robot.segments()
    # The curvature jump where each segment's tendon ends (none past the last tendon).
    jumps = [zero if k is None else tau[k] / EI for _, _, k in segments]
    n = solver.steps_per_segment
    if curve_points is None and isinstance(adjoint, FixedStepAdjoint):
        oks = []
        for (start, end, _), jump in zip(segments, jumps):
            state, ok = _integrate_segment(solver.ode_solver, n, state, (end - start, EI, F), jump)
            oks.append(ok)
        residual = state[5] - moment / EI
        return residual, jnp.stack(state[:3]), jnp.all(jnp.stack(oks)), None
    if curve_points is None:
        saveat = dfx.SaveAt(t1=True)
    else:
        saveat = dfx.SaveAt(ts=jnp.linspace(0.0, 1.0, curve_points))
    ok = jnp.array(True)
    s_parts, curve_parts = [], []
    for (start, end, _), jump in zip(segments, jumps):
        ell = end - start
        sol = dfx.diffeqsolve(
            _TERM,
            solver.ode_solver,
            t0=0.0,
            t1=1.0,
            dt0=1.0 / n,
            y0=state,
            args=(ell, EI, F),
            stepsize_controller=dfx.ConstantStepSize(),
            adjoint=adjoint,
            saveat=saveat,
            max_steps=n,
            throw=False,
        )
        ok = ok & (sol.result == dfx.RESULTS.successful)
        if curve_points is not None:
            s_parts.append(start + sol.ts * ell)
            curve_parts.append(jnp.stack([sol.ys[0], sol.ys[1], sol.ys[2], sol.ys[5]], axis=-1))
        state = tuple(y[-1] for y in sol.ys)
        state = (*state[:5], state[5] - jump)
    residual = state[5] - moment / EI
    curves = None
    if curve_points is not None:
        curves = (jnp.concatenate(s_parts), jnp.concatenate(curve_parts))
    return residual, jnp.stack(state[:3]), ok, curves


def unloaded_tip_pose(robot: PlanarTendonRobot, tau: ArrayLike, moment: ArrayLike = 0.0):
    """The closed-form tip pose for zero tip force: a chain of circular arcs, each
    segment of constant curvature $(\\sum_{j \\ge k} \\tau_j + M)/EI$ (paper §II, the
    piecewise constant-curvature model)."""
    tau = jnp.asarray(tau, dtype=float)
    EI = robot.EI
    x = y = theta = jnp.zeros((), dtype=tau.dtype)
    for start, end, tendon in robot.segments():
        ell = end - start
        if tendon is None:
            bending = jnp.asarray(moment, dtype=tau.dtype)
        else:
            bending = jnp.sum(tau[tendon:]) + moment
        angle = bending / EI * ell
        half = angle / 2
        chord = ell * jnp.sinc(half / jnp.pi)  # 2 sin(a/2)/κ, stable as κ → 0
        x = x + chord * jnp.cos(theta + half)
        y = y + chord * jnp.sin(theta + half)
        theta = theta + angle
    return jnp.stack([x, y, theta])


def _initial_guess(robot, tau, F, moment):
    """EI u(0) = Στ + M + x_L F_y − y_L F_x at the unloaded tip (exact moment balance
    about the base, linearised in F)."""
    x_l, y_l, _ = unloaded_tip_pose(robot, tau, moment)
    return (jnp.sum(tau) + moment + x_l * F[1] - y_l * F[0]) / robot.EI


def _residual_and_pose(u0, params, solver, adjoint):
    robot, tau, F, moment = params
    residual, pose, ok, _ = _integrate(u0, robot, tau, F, moment, solver, adjoint=adjoint)
    return (residual, pose), ok


def _with_slope(u0, params, solver, adjoint):
    """`(residual, pose)` at `u0` and their derivatives in u(0), from one integration
    (a forward-mode pass with a unit tangent in u(0), i.e. the variational equation
    integrated alongside the rod)."""
    primal, slope, ok = jax.jvp(
        lambda u: _residual_and_pose(u, params, solver, adjoint),
        (u0,),
        (jnp.ones_like(u0),),
        has_aux=True,
    )
    return (primal, slope), ok


@ft.partial(jax.custom_jvp, nondiff_argnums=(2,))
def _newton_residual_fn(u0, params, solver):
    return _residual_and_pose(u0, params, solver, solver.newton_adjoint)[0][0]


def _newton_residual_jvp(solver, primals, tangents):
    """Newton linearises the residual in u(0) once per iteration. This rule makes that
    one integration (value and slope together) instead of a primal pass followed by a
    tangent pass: under `jax.linearize` the unit-tangent pass is all primal work, and
    the linear map left is a multiplication by the slope. (Newton never differentiates
    in the parameters; should anything else, their tangent costs a second pass.)"""
    u0, params = primals
    u0_dot, params_dot = tangents
    ((residual, _), (r_u, _)), _ = _with_slope(u0, params, solver, solver.newton_adjoint)
    residual_dot = r_u * _instantiate(u0_dot, u0)
    if not all(
        isinstance(t, SymbolicZero)
        for t in jax.tree_util.tree_leaves(params_dot, is_leaf=lambda t: isinstance(t, SymbolicZero))
    ):
        _, r_p = jax.jvp(
            lambda p: _residual_and_pose(u0, p, solver, solver.newton_adjoint)[0][0],
            (params,),
            (_instantiate(params_dot, params),),
        )
        residual_dot = residual_dot + r_p
    return residual, residual_dot


_newton_residual_fn.defjvp(_newton_residual_jvp, symbolic_zeros=True)


def _newton_residual(u0, args):
    robot, tau, F, moment, solver = args
    return _newton_residual_fn(u0, (robot, tau, F, moment), solver)


@ft.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _base_curvature(solver: ShootingSolver, params, guess):
    """The root u*(params) of the shooting residual, with Newton's status.

    Returns `(u*, converged, max_steps_reached, num_steps)`. Differentiated by the
    implicit function theorem (`_base_curvature_jvp`), never through the iterations.
    """
    robot, tau, F, moment = params
    root = optx.root_find(
        _newton_residual,
        solver.root_finder,
        guess,
        (robot, tau, F, moment, solver),
        max_steps=solver.max_newton_steps,
        throw=False,
    )
    converged = root.result == optx.RESULTS.successful
    max_steps_reached = root.result == optx.RESULTS.nonlinear_max_steps_reached
    return root.value, converged, max_steps_reached, root.stats["num_steps"]


def _tangents_at_root(solver, params, params_dot, u_star):
    r"""The implicit function theorem at the root, from one integration.

    $R(u^*(p), p) = 0 \Rightarrow \dot u^* = -R_p\dot p / R_u$ and
    $\dot{\text{pose}} = \text{pose}_p\dot p + \text{pose}_u\dot u^*$. The pass is
    forward mode in $p$ (tangent $\dot p$) of a function whose value already carries
    the slopes $R_u$, $\text{pose}_u$ (a unit tangent in u(0)); everything is
    integrated under `solver.ode_adjoint`, so the rule is linear in $\dot p$ and itself
    differentiable in both modes (`jax.grad`, higher derivatives).

    Returns `((residual, pose, ok), (u_dot, residual_dot, pose_dot))`.
    """
    adjoint = solver.ode_adjoint
    ((residual, pose), (r_u, pose_u)), ((r_p, pose_p), _), ok = jax.jvp(
        lambda p: _with_slope(u_star, p, solver, adjoint),
        (params,),
        (_instantiate(params_dot, params),),
        has_aux=True,
    )
    u_dot = -r_p / r_u
    pose_dot = pose_p + pose_u * u_dot
    return (residual, pose, ok), (u_dot, r_p + r_u * u_dot, pose_dot)


@_base_curvature.defjvp
def _base_curvature_jvp(solver, primals, tangents):
    params, guess = primals
    params_dot, _ = tangents
    out = _base_curvature(solver, params, guess)
    _, (u_dot, _, _) = _tangents_at_root(solver, params, params_dot, out[0])
    return out, (u_dot, *_float0(out[1:]))


@ft.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _solve_at_root(solver: ShootingSolver, params, guess):
    """`(u*, residual, pose, integrated, converged, max_steps_reached, num_steps)`: the
    root, the rod integrated at it, and whether that integration and Newton succeeded. Its derivative (`_tangents_at_root`) costs one
    integration, whatever the number of tangent directions (`jax.jacfwd` batches them)."""
    u_star, *status = _base_curvature(solver, params, guess)
    (residual, pose), ok = _residual_and_pose(u_star, params, solver, solver.ode_adjoint)
    return (u_star, residual, pose, ok, *status)


@_solve_at_root.defjvp
def _solve_at_root_jvp(solver, primals, tangents):
    params, guess = primals
    params_dot, _ = tangents
    u_star, *status = _base_curvature(solver, params, guess)
    (residual, pose, ok), (u_dot, residual_dot, pose_dot) = _tangents_at_root(
        solver, params, params_dot, u_star
    )
    primal_out = (u_star, residual, pose, ok, *status)
    return primal_out, (u_dot, residual_dot, pose_dot, *_float0((ok, *status)))


def _float0(xs):
    return tuple(np.zeros(jnp.shape(x), dtype=jax.dtypes.float0) for x in xs)


def _instantiate(tangent, primal):
    """Replace symbolic-zero tangents with explicit zeros of the primal's shape (float0
    for an integer or boolean primal, such as a traced candidate index)."""

    def zeros(p):
        p = jnp.asarray(p)
        if jnp.issubdtype(p.dtype, jnp.inexact):
            return jnp.zeros_like(p)
        return np.zeros(p.shape, dtype=jax.dtypes.float0)

    return jax.tree_util.tree_map(
        lambda t, p: zeros(p) if isinstance(t, SymbolicZero) else t,
        tangent,
        primal,
        is_leaf=lambda t: isinstance(t, SymbolicZero),
    )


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
        guess = lax.stop_gradient(_initial_guess(robot, tau, F, moment))
    else:
        guess = jnp.asarray(u0, dtype=tau.dtype)
        if guess.shape != ():
            raise ValueError(f"u0 must be a scalar (1/m), got shape {guess.shape}")
    u0_star, residual, pose, ok, newton_ok, newton_max_steps, num_steps = _solve_at_root(
        solver, (robot, tau, F, moment), guess
    )
    curves = None
    if curve_points is not None:
        _, _, curve_ok, curves = _integrate(u0_star, robot, tau, F, moment, solver, curve_points)
        ok = ok & curve_ok
    finite = jnp.all(jnp.isfinite(pose)) & jnp.isfinite(u0_star) & jnp.isfinite(residual)
    result = RESULTS.where(
        newton_ok,
        RESULTS.successful,
        RESULTS.where(
            newton_max_steps,
            RESULTS.newton_max_steps_reached,
            RESULTS.newton_failed,
        ),
    )
    result = RESULTS.where(ok, result, RESULTS.integration_failed)
    result = RESULTS.where(finite, result, RESULTS.nonfinite)
    failed = result != RESULTS.successful
    pose = jnp.where(failed, jnp.nan, pose)
    if throw:
        pose = result.error_if(pose, failed)
    s, curve = (None, None) if curves is None else curves
    return RodSolution(
        tip_pose=pose,
        u0=u0_star,
        residual=residual,
        result=result,
        num_steps=num_steps,
        s=s,
        curve=curve,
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
    if throw and is_concrete(robot, tau, F, kwargs):  # eager: the throw=False program, then raise
        sol = solve_rod(robot, tau, F, **kwargs)  # throw=False, its default (one jit cache key)
        raise_if_failed(sol.result)
        return sol.tip_pose
    return solve_rod(robot, tau, F, throw=throw, **kwargs).tip_pose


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
    if throw and is_concrete(robot, tau, F, kwargs):  # eager: the throw=False program, then raise
        _, J, C, sol = tip_pose_and_jacobians(robot, tau, F, **kwargs)  # throw=False, its default
        raise_if_failed(sol.result)
        return J, C
    _, J, C, _ = tip_pose_and_jacobians(robot, tau, F, throw=throw, **kwargs)
    return J, C
