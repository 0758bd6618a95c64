"""Solving the spatial rod: the shooting core on the base wrench, its result, and
the pose derivatives in the tangent space."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ..core import RESULTS
from ..numerics import ShootingParams, ShootingProblem, Stability, conjugate_point_matrices, determinants, hat
from ..numerics import is_stable, mask_failed, shoot, shooting_result, unstable_where, vee
from ..numerics import without_gradient
from ._checks import check_loads
from ._layout import Piece, layout
from ._rod import Loads, initial_guess, integrate
from ._solver import SpatialSolver, approximate_slope, exact_newton

if TYPE_CHECKING:
    from ._robot import SpatialTendonRobot


class SpatialRodSolution(eqx.Module):
    """The result of a spatial solve (`SpatialTendonRobot.solve`).

    **Fields:**

    - `position` (3,), `rotation` (3, 3): the tip pose (world; `rotation` maps body to
        world). NaN when the solve failed.
    - `base_wrench` (6,): the base internal force and moment `[n(0); m(0)]` found by
        the shooting method (a warm start for a nearby solve, `guess=`).
    - `residual` (6,): the tip wrench mismatch at the root (N, N m).
    - `result`: a `contforce.RESULTS`; `num_steps`: Newton iterations.
    - `s` (K,), `positions` (K, 3), `rotations` (K, 3, 3): the backbone at the
        requested `sample_at` arc lengths (None unless asked).
    """

    position: Float[Array, "3"]
    rotation: Float[Array, "3 3"]
    base_wrench: Float[Array, "6"]
    residual: Float[Array, "6"]
    result: RESULTS
    num_steps: Int[Array, ""]
    s: Float[Array, " K"] | None = None
    positions: Float[Array, "K 3"] | None = None
    rotations: Float[Array, "K 3 3"] | None = None

    @property
    def converged(self):
        """True where the solve succeeded."""
        return self.result == RESULTS.successful


class _Config(NamedTuple):
    """An integration's static configuration: the pieces, the solver, kink forces."""

    pieces: tuple[Piece, ...]
    solver: SpatialSolver
    kink: bool


def _shoot(x0, params: ShootingParams, config: _Config):
    """The shooting core's view of the rod: `((residual, (p, R, samples)), ok)` from
    the base wrench; the tip force and moment are `params.tip`."""
    robot, rod, points, distributed, density = params.slow
    loads = Loads(params.tip[:3], params.tip[3:], points, distributed, density)
    residual, p, R, ok, samples = integrate(x0, robot, rod, params.fast, loads, config.pieces,
                                            config.solver, config.kink)
    return (residual, (p, R, tuple(samples[j] for j in sorted(samples)))), ok


def _problem(pieces, solver: SpatialSolver, kink: bool) -> ShootingProblem:
    """Newton's slope from `jacobian_steps` steps (each piece its share, at least one)
    and `jacobian_solver` where set, else exact; the retry by exact Newton where the
    slope is approximate and `retry_exact`."""
    config = _Config(pieces, solver, kink)
    slope = config
    if solver.jacobian_steps is not None and solver.jacobian_steps < solver.steps:
        ratio = solver.jacobian_steps / solver.steps
        slope = slope._replace(pieces=tuple(p._replace(steps=max(1, math.ceil(p.steps * ratio - 1e-9)))
                                            for p in pieces))
    if solver.jacobian_solver is not None:
        slope = slope._replace(solver=dataclasses.replace(solver, ode_solver=solver.jacobian_solver))
    retry = exact_newton(solver) if solver.retry_exact and approximate_slope(solver) else None
    return ShootingProblem(integrate=_shoot, config=config, newton_config=config, slope_config=slope,
                           root_finder=solver.root_finder, max_steps=solver.max_newton_steps,
                           retry_finder=retry)


def solve(robot: SpatialTendonRobot, tensions, loads: Loads, pieces, *, guess=None,
          num_samples: int = 0, sample_s=None, throw: bool = False) -> SpatialRodSolution:
    """Shoot on the base wrench (not jitted here: `SpatialTendonRobot.solve` is)."""
    rod = robot.rod_data()
    bare = robot.without_solver()
    default = initial_guess(bare, rod, tensions, loads, pieces)
    guess = default if guess is None else jnp.where(jnp.isnan(guess), default, guess)
    params = ShootingParams(tensions, (bare, rod, loads.point_forces, loads.distributed, loads.density),
                            jnp.concatenate([loads.force, loads.moment]))
    shot = shoot(_problem(pieces, robot.solver, robot.kink_forces), params, guess)
    p, R, samples = shot.outputs
    positions = rotations = None
    if num_samples:
        positions = jnp.stack([q for q, _ in samples])
        rotations = jnp.stack([Rs for _, Rs in samples])
    result = shooting_result(shot.root_result, shot.ok, p, R, shot.value, positions)
    if robot.solver.stability is not None:
        M, _ = stability_matrices(bare, rod, tensions, loads, pieces, shot.value, robot.solver, robot.kink_forces)
        result = unstable_where(result, M)
    p, R, positions, rotations = mask_failed(result, (p, R, positions, rotations))
    if throw:
        p = result.error_if(p, result != RESULTS.successful)
    return SpatialRodSolution(
        position=p,
        rotation=R,
        base_wrench=shot.value,
        residual=shot.residual,
        result=result,
        num_steps=shot.num_steps,
        s=sample_s,
        positions=positions,
        rotations=rotations,
    )


def stability_matrices(robot, rod, tensions, loads: Loads, pieces, x, solver: SpatialSolver, kink: bool):
    """The conjugate-point test's matrices and their arc lengths for the equilibrium of
    base wrench `x`: Jacobi fields in the base orientation's tangent δθ and the base
    wrench, the orientation's tangent vee(Rᵀ δR) at the base and after every step."""
    robot, rod, tensions, loads, x = without_gradient((robot, rod, tensions, loads, x))

    def fields(z):
        R0 = jnp.eye(3, dtype=z.dtype) + hat(z[:3])  # first order at z = 0: δR = δθ^
        residual, *_, (s, Rs) = integrate(z[3:], robot, rod, tensions, loads, pieces, solver, kink, R0=R0, path=True)
        return (residual, Rs), (s, Rs)

    z = jnp.concatenate([jnp.zeros(3, x.dtype), x])
    (J_r, dRs), (s, Rs) = jax.jacfwd(fields, has_aux=True)(z)
    J_k = jax.vmap(lambda R, dR: jax.vmap(lambda d: vee(R.T @ d), in_axes=2, out_axes=1)(dR))(Rs, dRs)
    return conjugate_point_matrices(J_r, J_k), s


def pose_tangent(p, R, dp, dR):
    """A pose derivative in the tangent `[δp; δφ]` with δR = δφ^ R :
    `dp` (3, k), `dR` (3, 3, k) -> (6, k)."""
    dphi = jax.vmap(lambda W: vee(W @ R.T), in_axes=2, out_axes=1)(dR)
    return jnp.concatenate([dp, dphi], axis=0)


def result_of(sol):
    return sol.result


def _inputs(robot, tensions, force, moment, point_forces, guess, sample_at, density=None):
    """The checked inputs of a solve: `(tensions, loads, pieces, guess)`."""
    tensions, force, moment = check_loads(robot, tensions, force, moment)
    dtype = tensions.dtype
    points = []
    for s, P in point_forces:
        P = jnp.asarray(P, dtype=dtype)
        if P.shape != (3,):
            raise ValueError(f"a point force must have shape (3,) (N, world), got shape {P.shape}")
        points.append(P)
    at = [s for s, _ in point_forces]
    if robot.discs:  # each disc's weight, a point force at it
        weight = robot.disc_weight.astype(dtype)
        points.extend(weight for _ in robot.discs)
        at.extend(robot.discs)
    pieces = layout(tuple(t.end for t in robot.tendons), robot.length_hint, tuple(at), sample_at, robot.solver,
                    robot.discs)
    if density is not None:
        density = eqx.tree_at(lambda d: d.coefficients, density, jnp.asarray(density.coefficients, dtype=dtype))
    loads = Loads(force, moment, tuple(points), robot.weight_per_length.astype(dtype), density)
    guess = jnp.asarray(guess, dtype=dtype)
    if guess.shape != (6,):
        raise ValueError(f"guess must be a base wrench of shape (6,), got shape {guess.shape}")
    return tensions, loads, pieces, guess


@eqx.filter_jit
def solve_checked(robot, tensions, force, moment, point_forces, guess, sample_at, density=None, *, throw=False):
    tensions, loads, pieces, guess = _inputs(robot, tensions, force, moment, point_forces, guess, sample_at,
                                             density)
    s = jnp.asarray(sample_at, dtype=tensions.dtype) if sample_at else None
    return solve(robot, tensions, loads, pieces, guess=guess, num_samples=len(sample_at), sample_s=s, throw=throw)


@eqx.filter_jit
def stability_checked(robot, tensions, force, moment, point_forces, guess, density=None) -> Stability:
    tensions, loads, pieces, guess = _inputs(robot, tensions, force, moment, point_forces, guess, (), density)
    unchecked = eqx.tree_at(lambda r: r.solver.stability, robot, None, is_leaf=lambda x: x is None)
    sol = solve(unchecked, tensions, loads, pieces, guess=guess)  # the test once, below
    M, s = stability_matrices(robot.without_solver(), robot.rod_data(), tensions, loads, pieces, sol.base_wrench,
                              robot.solver, robot.kink_forces)
    return Stability(s, determinants(M), is_stable(M), unstable_where(sol.result, M))


@eqx.filter_jit
def pose_jacobians(robot, tensions, load, extra_moment, *, throw=False):
    """The tip pose and its tangent-space Jacobians in the tensions and the robot's
    estimated `load` (plus a fixed tip moment), from one `jax.jacfwd` pass."""

    def pose(t, f):
        force, moment, points = robot.loads_of(f)
        sol = robot.solve(t, force, moment + extra_moment, point_forces=points, density=robot.load.density(f),
                          throw=throw)
        return (sol.position, sol.rotation), sol

    ((dp_t, dp_f), (dR_t, dR_f)), sol = jax.jacfwd(pose, argnums=(0, 1), has_aux=True)(tensions, load)
    p, R = sol.position, sol.rotation
    return p, R, pose_tangent(p, R, dp_t, dR_t), pose_tangent(p, R, dp_f, dR_f), sol


@eqx.filter_jit
def sensor_jacobians(robot, tensions, load):
    """The sensor's output and its tangent-space Jacobians (positions, then the tip
    orientation's δφ) from one `jax.jacfwd` pass."""
    sensor = robot.sensor

    def out(t, f):
        force, moment, points = robot.loads_of(f)
        sol = robot.solve(t, force, moment, point_forces=points, sample_at=sensor.sample_at(),
                          density=robot.load.density(f))
        return (sensor.positions(sol), sol.rotation), sol

    ((dp_t, dp_f), (dR_t, dR_f)), sol = jax.jacfwd(out, argnums=(0, 1), has_aux=True)(tensions, load)
    J = sensor.tangent(sol.rotation, dp_t, dR_t)
    C = sensor.tangent(sol.rotation, dp_f, dR_f)
    return sensor.value(sol), J, C, sol.result
