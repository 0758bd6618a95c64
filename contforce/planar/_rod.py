r"""The planar rod's equations: the elastica's vector field in the state
$[x, y, \theta, \cos\theta, \sin\theta, u]$ (polynomial: no transcendental
functions per stage; the redundant $\cos\theta, \sin\theta$ are exact for the exact
flow), its integration segment by segment over a normalised arc length
$\sigma \in [0, 1]$ with $ds = \ell\,d\sigma$ (static intervals even for a traced
length), the closed-form unloaded pose, and Newton's initial guess."""

from __future__ import annotations

from typing import TYPE_CHECKING

import diffrax as dfx
import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from ..numerics import FixedStepAdjoint, fixed_step_solve
from ._solver import ShootingSolver

if TYPE_CHECKING:
    from ._robot import PlanarTendonRobot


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
    its transformations, JVP and batching, are cached the same way); the segments stay
    separate loops."""
    state, ok = fixed_step_solve(ode_solver, _TERM, state, args, steps)
    return (*state[:5], state[5] - jump), ok


def integrate_rod(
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


def rotation_path(z: Array, robot: PlanarTendonRobot, tau: Array, F: Array, moment: Array, solver: ShootingSolver):
    """The rod integrated from the base angle `z[0]` and curvature `z[1]` (the base
    coordinates of the conjugate-point test's Jacobi fields): `(residual, thetas)`, the
    tip residual and θ at the base and after every step (`rotation_arc_lengths`)."""
    EI = robot.EI
    theta0, u0 = z[0], z[1]
    zero = jnp.zeros_like(u0)
    state = (zero, zero, theta0, jnp.cos(theta0), jnp.sin(theta0), u0)
    thetas = [theta0[None]]
    for start, end, k in robot.segments():
        state, _, ys = fixed_step_solve(solver.ode_solver, _TERM, state, (end - start, EI, F), solver.steps_per_segment,
                                        save_steps=True)
        thetas.append(ys[2])
        state = (*state[:5], state[5] - (zero if k is None else tau[k] / EI))
    return state[5] - moment / EI, jnp.concatenate(thetas)


def rotation_arc_lengths(robot: PlanarTendonRobot, solver: ShootingSolver) -> Array:
    """The arc lengths of `rotation_path`'s samples (the base, then every step's end)."""
    n = solver.steps_per_segment
    dtype = robot.length.dtype
    parts = [jnp.zeros((1,), dtype)]
    for start, end, _ in robot.segments():
        parts.append(start + (end - start) * jnp.arange(1, n + 1, dtype=dtype) / n)
    return jnp.concatenate(parts)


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


def initial_guess(robot, tau, F, moment):
    """EI u(0) = Στ + M + x_L F_y − y_L F_x at the unloaded tip (exact moment balance
    about the base, linearised in F)."""
    x_l, y_l, _ = unloaded_tip_pose(robot, tau, moment)
    return (jnp.sum(tau) + moment + x_l * F[1] - y_l * F[0]) / robot.EI
