r"""The spatial rod: the Cosserat-rod statics of a tendon-driven robot with general
tendon routing (Rucker & Webster, IEEE T-RO 2011; SPATIAL.md sections 1-3), and its
shooting solver.

Design (the planar solver's, in 3-D):

- The state along the backbone is $(p, R, n_b, m_b)$: position, orientation (body to
  world) and the internal force and moment in the body frame; the six unknowns of the
  shooting method are the base wrench $(n(0), m(0))$ (world = body at the base).
  Strains come from the constitutive law, $u = K_{bt}^{-1} m_b$ and, for the
  extensible rod, $v = v^* + K_{se}^{-1} n_b$ (Kirchhoff: $v \equiv e_3$).
- The tendons' distributed loads make the strain rates solve the linear system of
  SPATIAL.md section 2 (3×3 for Kirchhoff, 6×6 by its Schur complement otherwise),
  written out with closed-form 3×3 inverses so that XLA fuses a whole stage.
- The backbone is cut at every tendon termination, point load and requested sample
  point; each piece is integrated over a normalised arc length by a fixed-step,
  stage-unrolled Runge--Kutta method (`fixed_step_solve`, one `lax.scan`), its steps
  in proportion to its length. At a cut the internal wrench jumps by the tendon's end
  force, the point load and (by default) the kink forces of the continuing tendons,
  which make the jump a small implicit equation solved by Newton in-line.
- The root find is optimistix's Newton on the tip wrench mismatch (world frame),
  started from the base wrench of the rod's global balance evaluated on its unloaded
  constant-curvature shape. Its derivative is the implicit function theorem (custom
  JVP rules on the root and on the solution), in forward and reverse mode and to any
  order, never through the iterations; the tip force and moment's columns cost no
  integration (they enter only the tip's boundary condition).
"""

from __future__ import annotations

import dataclasses
import functools as ft
import math
from typing import TYPE_CHECKING, NamedTuple

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
import optimistix as optx
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array, Float, Int

from .._results import RESULTS
from ..mechanics._integrator import LoopedRungeKutta, fixed_step_solve
from ..mechanics._shooting import _instantiate

if TYPE_CHECKING:
    from ._robot import SpatialTendonRobot


class SpatialSolver(eqx.Module):
    """Settings of the spatial shooting solver (a strategy object, the robot's `solver`).

    **Arguments:**

    - `ode_solver`: the fixed-step diffrax solver; default Tsit5 with its stages in a
        loop (`LoopedRungeKutta`: half the compile time of the unrolled stages for this
        vector field, for about a third more run time; `UnrolledRungeKutta()` is the
        other choice).
    - `steps`: the number of steps over the whole backbone; each piece between cuts
        (terminations, point loads, samples) gets its share by length, at least
        `min_piece_steps`. The default, 24, keeps the tip within 1e-10 m of a SciPy
        DOP853 solution at rtol 1e-12 over the default robot's envelope
        (`tests/test_spatial.py`).
    - `min_piece_steps`: the fewest steps of a piece.
    - `root_finder`: optimistix root finder on the base wrench; default
        `optimistix.Newton(rtol=1e-10, atol=1e-10)` (atol in N and N m).
    - `max_newton_steps`: the most iterations before `RESULTS.newton_max_steps_reached`.
    - `kink_iterations`: Newton iterations of the implicit kink-force jump at a
        termination that other tendons continue past (quadratic; 3 reach round-off).
    - `jacobian_steps`: `None` (the default): Newton's slope is the exact Jacobian of
        the residual (quadratic convergence). An integer: the Jacobian of a coarser
        integration with that many steps (each piece its share, at least one). The
        residual is always integrated with `steps`, so this changes how fast Newton
        converges, never where, and the derivatives of the solution (J, C,
        `jax.grad`) stay exact: the implicit function theorem uses the exact Jacobian
        at the root. With 3, the default robot's 10,000 envelope points still take 4.04
        Newton iterations on average (5 at most) at a quarter of the cost per
        iteration, 3-4x faster batched (`benchmarks/spatial_peers.py`). Not the default
        yet: vmapped over 1000 random envelope points of the two-segment robot at once,
        on 2 cores, the call never returns. It is a hang in XLA's multi-threaded CPU
        runtime, after compilation: every thread of the process waits for work (gdb)
        and the main thread for the result. Pinned to one core (`taskset -c 0`) the
        same 1000 points converge in 46 s with compilation, so the program itself is
        sound. With `retry_exact=False`, `--xla_cpu_multi_thread_eigen=false`,
        `--xla_cpu_use_xnnpack=false` or no YNN fusions, it still hangs (jax 0.10.2);
        with `XLA_FLAGS=--xla_cpu_enable_concurrency_optimized_scheduler=false` (set
        before JAX starts) it does not: 4000 such points in batches of 1000 converged
        in 33 s with compilation, none failed. Batches of 250 or 500, and the exact
        slope, run normally with XLA's defaults.
    - `jacobian_solver`: the fixed-step solver of that coarser integration; default
        `None`, `ode_solver`. A cheaper one (say Tsit5 when `ode_solver` is of higher
        order) makes Newton's slope cheaper still; the root and its derivatives are
        unchanged.
    - `retry_exact`: when Newton's slope is approximate (`jacobian_steps`,
        `jacobian_solver`, or a root finder other than `optimistix.Newton`, such as
        `optimistix.Chord`) and the root find fails, retry it once from the same
        initial guess by Newton on the exact slope (same tolerances); `num_steps` then
        counts both. Default `True`. Vmapped, the retry runs only while a lane of the
        batch needs it (a batch where none failed never runs it; the lanes that
        converged keep their root). A slope from one Tsit5 step with the chord method
        fails at about a quarter of the default robot's envelope; with the retry every
        point converges (`tests/test_spatial.py`, `benchmarks/spatial_envelope.py`).

    The defaults favour compile time (a Monte Carlo compiles once and runs wide
    batches). A real-time loop compiles once and then runs one step at a time: there
    `SpatialSolver(ode_solver=cf.UnrolledRungeKutta(), steps=16, jacobian_steps=3)`
    takes the paper EKF's step on the default robot from 13-14 ms to 3.3-4.7 ms
    (`benchmarks/spatial_cases.py`), with exact derivatives; 16 steps keep the tip
    within 1e-9 m of the converged solution over the default robot's envelope (8e-10 m
    at most over 300 random points; a 1 mm pose sensor cannot tell), and 2000 random
    envelope points of the default and the two-segment robot still all converge.
    Such a loop should also set its process up before JAX starts, with
    `cf.configure_realtime_cpu(1)` first thing: pinned to one core (XLA sizes its CPU
    thread pool by the process's CPUs, and for one point the pool's coordination costs
    more than the arithmetic; the step then takes 1.8 ms), and each while loop compiled
    into one kernel (README, "One core for one call" and "One kernel per loop").
    """

    ode_solver: dfx.AbstractSolver = LoopedRungeKutta()
    steps: int = eqx.field(static=True, default=24)
    min_piece_steps: int = eqx.field(static=True, default=3)
    root_finder: optx.AbstractRootFinder = optx.Newton(rtol=1e-10, atol=1e-10)
    max_newton_steps: int = eqx.field(static=True, default=30)
    kink_iterations: int = eqx.field(static=True, default=3)
    jacobian_steps: int | None = eqx.field(static=True, default=None)
    jacobian_solver: dfx.AbstractSolver | None = None
    retry_exact: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        for name in ("steps", "min_piece_steps", "max_newton_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"SpatialSolver: {name} must be >= 1")
        if self.jacobian_steps is not None and self.jacobian_steps < 1:
            raise ValueError("SpatialSolver: jacobian_steps must be >= 1 or None")
        if self.kink_iterations < 0:
            raise ValueError("SpatialSolver: kink_iterations must be >= 0")
        if not isinstance(self.retry_exact, bool):
            raise ValueError(f"SpatialSolver: retry_exact must be True or False, got {self.retry_exact!r}")
        for name, value, optional in (("ode_solver", self.ode_solver, False),
                                      ("jacobian_solver", self.jacobian_solver, True)):
            if not (isinstance(value, dfx.AbstractSolver) or (optional and value is None)):
                raise ValueError(f"SpatialSolver: {name} must be a diffrax solver (such as "
                                 f"contforce.UnrolledRungeKutta()), got {value!r}")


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


# --------------------------------------------------------------------------------------
# Small linear algebra, written out (fusable, cheap under vmap)
# --------------------------------------------------------------------------------------

_E3 = (0.0, 0.0, 1.0)


def hat(w):
    """The skew matrix of a 3-vector, `hat(w) @ x == cross(w, x)` (batched over
    leading axes)."""
    return _xhat(w)


def vee(W):
    """The 3-vector of the skew part of a 3×3 matrix (inverse of `hat` on skew matrices)."""
    return 0.5 * jnp.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0],
                            W[..., 1, 0] - W[..., 0, 1]], axis=-1)


# --------------------------------------------------------------------------------------
# The layout: where the backbone is cut
# --------------------------------------------------------------------------------------


class Cut(NamedTuple):
    """What happens at the end of a piece (all static)."""

    ending: tuple[int, ...]  # tendons that terminate here
    continuing: tuple[int, ...]  # tendons active on both sides
    loads: tuple[int, ...]  # indices of the point forces applied here
    samples: tuple[int, ...]  # indices of the sample points here
    tip: bool


class Piece(NamedTuple):
    start: float  # m
    end: float | None  # m; None: the tip (the robot's possibly traced length)
    steps: int
    active: tuple[int, ...]  # tendons along this piece
    cut: Cut


def layout(ends: tuple[float | None, ...], length: float, load_at: tuple[float, ...],
           sample_at: tuple[float, ...], solver: SpatialSolver) -> tuple[Piece, ...]:
    """The pieces of the backbone between cuts, from static arc lengths (m): tendon
    `ends` (None = tip), point-load positions and sample positions. A position within
    1e-12 L of the tip is the tip."""
    tol = 1e-12 * length

    def key(s):
        return None if s is None or abs(s - length) <= tol else s

    ends = tuple(key(s) for s in ends)
    load_at = tuple(key(s) for s in load_at)
    sample_at = tuple(key(s) for s in sample_at)
    interior = sorted({s for s in (*ends, *load_at, *sample_at) if s is not None})
    pieces = []
    start = 0.0
    for s in [*interior, None]:
        stop = length if s is None else s
        steps = max(solver.min_piece_steps, math.ceil(solver.steps * (stop - start) / length - 1e-9))
        active = tuple(i for i, e in enumerate(ends) if e is None or e >= stop - tol)
        ending = tuple(i for i, e in enumerate(ends) if e == s)
        continuing = tuple(i for i in active if i not in ending)
        cut = Cut(
            ending=ending,
            continuing=continuing,
            loads=tuple(j for j, a in enumerate(load_at) if a == s),
            samples=tuple(j for j, a in enumerate(sample_at) if a == s),
            tip=s is None,
        )
        pieces.append(Piece(start, s, steps, active, cut))
        start = stop
    return tuple(pieces)


# --------------------------------------------------------------------------------------
# The rod ODE
# --------------------------------------------------------------------------------------


class RodData(eqx.Module):
    """What the vector field needs of the robot, precomputed once per solve."""

    K_se: Array
    K_bt: Array
    K_se_inv: Array
    K_bt_inv: Array
    routings: tuple
    kirchhoff: bool = eqx.field(static=True)

    def strains(self, n_b, m_b):
        e3 = jnp.asarray(_E3, dtype=m_b.dtype)
        u = self.K_bt_inv @ m_b
        v = e3 if self.kirchhoff else e3 + self.K_se_inv @ n_b
        return v, u


# The vector field is written with elementwise operations and small reductions only
# (no matrix-product library calls, which XLA cannot fuse on a CPU): a whole
# Runge--Kutta stage then compiles to a few fused loops, batched over `vmap` lanes.


def _mv(M, x):
    """M x for (..., 3, 3) and (..., 3)."""
    return jnp.sum(M * x[..., None, :], axis=-1)


def _mtv(M, x):
    """Mᵀ x."""
    return jnp.sum(M * x[..., :, None], axis=-2)


def _mm(A, B):
    return jnp.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)


def _xcross(a, b):
    """a × b along the last axis, by slices (fusible)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return jnp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _xhat(w):
    z = jnp.zeros_like(w[..., 0])
    w0, w1, w2 = w[..., 0], w[..., 1], w[..., 2]
    return jnp.stack([
        jnp.stack([z, -w2, w1], axis=-1),
        jnp.stack([w2, z, -w0], axis=-1),
        jnp.stack([-w1, w0, z], axis=-1),
    ], axis=-2)


def _xinv3(M):
    """The inverse of a 3×3 matrix: its rows' cross products over the determinant."""
    cof = jnp.stack([_xcross(M[1], M[2]), _xcross(M[2], M[0]), _xcross(M[0], M[1])])
    return cof.T / jnp.sum(M[0] * cof[0])


def _routing_stack(rod: RodData, active, s):
    """`(r, r', r'')` of the active tendons at `s`, stacked (k, 3); r', r'' are None
    when every active tendon is straight (their terms vanish)."""
    parts = [rod.routings[i](s) for i in active]
    r = jnp.stack([x[0] for x in parts])
    if all(rod.routings[i].is_straight for i in active):
        return r, None, None
    return r, jnp.stack([x[1] for x in parts]), jnp.stack([x[2] for x in parts])


class _TendonLoads(NamedTuple):
    r"""The active tendons' distributed loads at one arc length, in the rank-one form
    $A_i = k_i(|\dot p_i|^2 I - \dot p_i \dot p_i^T)$, $k_i = \tau_i/|\dot p_i|^3$
    (SPATIAL.md section 2): per tendon `r`, `pd` (k, 3), `k`, `n2` (k,); summed `H`,
    `a`, `b`."""

    r: Array
    pd: Array
    k: Array
    n2: Array
    H: Array
    a: Array
    b: Array

    def A_times(self, x):
        """A_i x for each tendon (k, 3), x (k, 3) or (3,)."""
        return self.k[:, None] * (self.n2[:, None] * x - self.pd * jnp.sum(self.pd * x, -1, keepdims=True))

    def G_times(self, x):
        """G x = Σ −A_i (r_i × x)."""
        return -jnp.sum(self.A_times(_xcross(self.r, x)), axis=0)

    def GT_times(self, y):
        """Gᵀ y = Σ r_i × (A_i y)."""
        return jnp.sum(_xcross(self.r, self.A_times(y)), axis=0)

    def A(self):
        eye = jnp.eye(3, dtype=self.k.dtype)
        return jnp.sum(self.k[:, None, None] * (self.n2[:, None, None] * eye
                                                 - self.pd[:, :, None] * self.pd[:, None, :]), axis=0)

    def G(self):
        """G = Σ −A_i r̂_i, as a matrix (its columns G e_j)."""
        eye = jnp.eye(3, dtype=self.k.dtype)
        return jnp.stack([self.G_times(eye[j]) for j in range(3)], axis=-1)


def _tendon_terms(rod: RodData, tensions, active, s, u, v) -> _TendonLoads:
    """The active tendons' loads at `s` (SPATIAL.md section 2), all at once."""
    r, dr, ddr = _routing_stack(rod, active, s)
    tau = jnp.stack([tensions[i] for i in active])
    pd = _xcross(u, r) + v  # (k, 3)
    if dr is not None:
        pd = pd + dr
    n2 = jnp.sum(pd * pd, axis=-1)
    k = tau / (n2 * jnp.sqrt(n2))
    w = _xcross(u, pd)
    if dr is not None:
        w = w + _xcross(u, dr) + ddr
    a_k = k[:, None] * (n2[:, None] * w - pd * jnp.sum(pd * w, -1, keepdims=True))
    # H_i = -r̂ A_i r̂ = k n2 (|r|² I - r rᵀ) - k c cᵀ with c = r × ṗ.
    c = _xcross(r, pd)
    eye = jnp.eye(3, dtype=u.dtype)
    r2 = jnp.sum(r * r, axis=-1)
    kn2 = (k * n2)[:, None, None]
    H = jnp.sum(kn2 * (r2[:, None, None] * eye - r[:, :, None] * r[:, None, :])
                - k[:, None, None] * c[:, :, None] * c[:, None, :], axis=0)
    return _TendonLoads(r, pd, k, n2, H, a_k.sum(0), _xcross(r, a_k).sum(0))


def _vector_field(sigma, state, args):
    """d/dσ of `(p, R, n_b, m_b)` on a piece `[s0, s0 + ell]` (σ ∈ [0, 1])."""
    ell, s0, rod, tensions, f_world, active = args
    _, R, n_b, m_b = state
    s = s0 + ell * sigma
    e3 = jnp.asarray(_E3, dtype=m_b.dtype)
    u = _mv(rod.K_bt_inv, m_b)
    v = e3 if rod.kirchhoff else e3 + _mv(rod.K_se_inv, n_b)
    f_b = _mtv(R, f_world)
    t = _tendon_terms(rod, tensions, active, s, u, v)
    if rod.kirchhoff:
        c = -_xcross(u, m_b) - _xcross(e3, n_b) - t.b
        du = _mv(_xinv3(rod.K_bt + t.H), c)
        dn = -_xcross(u, n_b) - t.G_times(du) - t.a - f_b
    else:
        G = t.G()
        d = -_xcross(u, n_b) - f_b - t.a
        c = -_xcross(u, m_b) - _xcross(v, n_b) - t.b
        P_inv = _xinv3(rod.K_se + t.A())
        PiG = _mm(P_inv, G)
        Pid = _mv(P_inv, d)
        du = _mv(_xinv3(rod.K_bt + t.H - _mm(G.T, PiG)), c - _mv(G.T, Pid))
        dv = Pid - _mv(PiG, du)
        dn = _mv(rod.K_se, dv)
    dm = _mv(rod.K_bt, du)
    return (ell * _mv(R, v), ell * _mm(R, _xhat(u)), ell * dn, ell * dm)


_TERM = dfx.ODETerm(_vector_field)


@eqx.filter_jit
def _integrate_piece(ode_solver, steps, state, args):
    return fixed_step_solve(ode_solver, _TERM, state, args, steps)


def _unit(x):
    return x / jnp.sqrt(x @ x)


def _tendon_direction(rod, i, s, u, v):
    r, dr, _ = rod.routings[i](s)
    return r, _unit(_xcross(u, r) + dr + v)


def _jump(state, s, rod, tensions, cut: Cut, point_world, moment_world, kink: bool, iterations: int):
    """The state just past a cut: the wrench minus the terminating tendons' end forces,
    the point loads and (with `kink`) the continuing tendons' kink forces."""
    p, R, n_b, m_b = state
    v, u = rod.strains(n_b, m_b)
    dn = jnp.zeros_like(n_b)
    dm = jnp.zeros_like(m_b)
    for k in cut.ending:
        r, t = _tendon_direction(rod, k, s, u, v)
        P = -tensions[k] * t
        dn, dm = dn + P, dm + _xcross(r, P)
    if point_world is not None:
        dn = dn + R.T @ point_world
    if moment_world is not None:
        dm = dm + R.T @ moment_world
    w1 = jnp.concatenate([n_b - dn, m_b - dm])
    # A Kirchhoff rod's strains jump only with its moment: a point force alone leaves the
    # continuing tendons' directions (and so their kink forces) unchanged.
    strains_jump = cut.ending or moment_world is not None or not rod.kirchhoff
    if kink and cut.continuing and iterations > 0 and not cut.tip and strains_jump:
        before = [_tendon_direction(rod, i, s, u, v) for i in cut.continuing]

        def g(w):
            v_, u_ = rod.strains(w[:3], w[3:])
            kn = jnp.zeros_like(n_b)
            km = jnp.zeros_like(m_b)
            for i, (r, t_minus) in zip(cut.continuing, before):
                K = tensions[i] * (_tendon_direction(rod, i, s, u_, v_)[1] - t_minus)
                kn, km = kn + K, km + _xcross(r, K)
            return w - w1 + jnp.concatenate([kn, km])

        w = w1
        for _ in range(iterations):
            w = w - jnp.linalg.solve(jax.jacfwd(g)(w), g(w))
        w1 = w
    return (p, R, w1[:3], w1[3:])


class Loads(NamedTuple):
    """The loads of one solve (arrays; positions are in the layout)."""

    force: Array  # (3,) tip force, world
    moment: Array  # (3,) tip moment, world
    point_forces: tuple[Array, ...]  # (3,) each, world, at the layout's load positions
    distributed: Array  # (3,) force per unit length, world (gravity included)


def _groups(pieces: tuple[Piece, ...]) -> list[tuple[Piece, ...]]:
    """Runs of consecutive pieces that one `lax.scan` can integrate: the same steps
    and active tendons, each but the last ending at a cut that only applies point
    loads or takes samples (no tendon ends there, not the tip); the last piece's cut
    (a termination, the tip) is applied after the scan. Sensors or loads at every disc
    then cost one traced integration, the tip's piece included, not one per disc (the
    compile time)."""

    def simple(piece):
        return not piece.cut.ending and not piece.cut.tip

    groups: list[list[Piece]] = []
    for piece in pieces:
        last = groups[-1] if groups else None
        if (last is not None and simple(last[-1]) and piece.steps == last[-1].steps
                and piece.active == last[-1].active):
            last.append(piece)
        else:
            groups.append([piece])
    return [tuple(g) for g in groups]


def _integrate(x0, robot: SpatialTendonRobot, rod: RodData, tensions, loads: Loads,
               pieces: tuple[Piece, ...], solver: SpatialSolver, kink: bool):
    """Integrate from the base wrench `x0`; returns `(residual, p, R, ok, samples)`."""
    dtype = x0.dtype
    state = (jnp.zeros(3, dtype), jnp.eye(3, dtype=dtype), x0[:3], x0[3:])
    ok = jnp.array(True)
    samples = {}
    zero = jnp.zeros(3, dtype)

    def point_at(cut):
        return sum(loads.point_forces[j] for j in cut.loads) if cut.loads else None

    def stop_of(piece):
        return robot.length if piece.end is None else jnp.asarray(piece.end, dtype)

    for group in _groups(pieces):
        last = group[-1]
        if len(group) > 1:
            # A run of uniform pieces: one scan, a point force (maybe 0) at each inner
            # cut; the last piece's cut (zero force in the scan) is applied below.
            template = group[0]
            starts = jnp.asarray([q.start for q in group], dtype)
            stops = jnp.stack([stop_of(q) for q in group]).astype(dtype)
            points = jnp.stack([zero if q is last or point_at(q.cut) is None else point_at(q.cut)
                                for q in group])

            def body(carry, xs, template=template):
                state, ok = carry
                s0, stop, point = xs
                args = (stop - s0, s0, rod, tensions, loads.distributed, template.active)
                state, piece_ok = _integrate_piece(solver.ode_solver, template.steps, state, args)
                jumped = _jump(state, stop, rod, tensions, template.cut, point, None, kink, solver.kink_iterations)
                return (jumped, ok & piece_ok), state  # the state at the piece's end, before its cut

            (_, ok_group), ends = jax.lax.scan(body, (state, ok), (starts, stops, points))
            ok = ok & ok_group
            state = jax.tree_util.tree_map(lambda x: x[-1], ends)  # the last piece's end, before its cut
            ps, Rs = ends[0], ends[1]
            for k, q in enumerate(group):
                for j in q.cut.samples:
                    samples[j] = (ps[k], Rs[k])
        else:
            s0 = jnp.asarray(last.start, dtype)
            args = (stop_of(last) - s0, s0, rod, tensions, loads.distributed, last.active)
            state, piece_ok = _integrate_piece(solver.ode_solver, last.steps, state, args)
            ok = ok & piece_ok
            for j in last.cut.samples:
                samples[j] = (state[0], state[1])
        cut = last.cut
        point = point_at(cut)
        moment = None
        if cut.tip:
            point = loads.force if point is None else point + loads.force
            moment = loads.moment
        state = _jump(state, stop_of(last), rod, tensions, cut, point, moment, kink, solver.kink_iterations)
    p, R, n_b, m_b = state
    residual = jnp.concatenate([R @ n_b, R @ m_b])
    return residual, p, R, ok, samples


# --------------------------------------------------------------------------------------
# The initial guess: global balance on the unloaded constant-curvature shape
# --------------------------------------------------------------------------------------


def initial_guess(robot: SpatialTendonRobot, rod: RodData, tensions, loads: Loads, pieces):
    r"""The base wrench of the rod's global balance (SPATIAL.md section 3) evaluated on
    the shape it takes under the tendons alone, approximated as constant curvature on
    each piece, $u = K_{bt}^{-1}\sum_{\text{active}} \tau_i\, e_3 \times r_i$ (exact for
    straight tendons; for other routings $r_i$ at the piece's start). Exact for
    straight tendons without external load, first order in the load otherwise."""
    dtype = tensions.dtype
    e3 = jnp.asarray(_E3, dtype=dtype)
    T = jaxlie.SE3.from_rotation_and_translation(jaxlie.SO3.identity(), jnp.zeros(3, dtype))
    f = loads.distributed
    n0 = jnp.zeros(3, dtype)
    m0 = jnp.zeros(3, dtype)
    zero_strain = (e3, jnp.zeros(3, dtype))
    for i in range(len(rod.routings)):
        r, t = _tendon_direction(rod, i, jnp.zeros((), dtype), zero_strain[1], e3)
        n0 = n0 - tensions[i] * t
        m0 = m0 - tensions[i] * _xcross(r, t)
    for piece in pieces:
        s0 = jnp.asarray(piece.start, dtype)
        stop = robot.length if piece.end is None else jnp.asarray(piece.end, dtype)
        ell = stop - s0
        m_b = jnp.zeros(3, dtype)
        for i in piece.active:
            r = rod.routings[i](s0)[0]
            m_b = m_b + tensions[i] * _xcross(e3, r)
        u = rod.K_bt_inv @ m_b
        twist = jnp.concatenate([e3, u])
        p_start = T.translation()
        p_mid = (T @ jaxlie.SE3.exp(twist * ell / 2)).translation()
        T = T @ jaxlie.SE3.exp(twist * ell)
        p_end = T.translation()
        # ∫ f ds and ∫ p × f ds over the piece (Simpson's rule).
        n0 = n0 + f * ell
        m0 = m0 + _xcross(ell * (p_start + 4 * p_mid + p_end) / 6, f)
        for j in piece.cut.loads:
            P = loads.point_forces[j]
            n0, m0 = n0 + P, m0 + _xcross(p_end, P)
        if piece.cut.tip:
            n0 = n0 + loads.force
            m0 = m0 + loads.moment + _xcross(p_end, loads.force)
    return jnp.concatenate([n0, m0])


# --------------------------------------------------------------------------------------
# The solve
# --------------------------------------------------------------------------------------


class _Static(NamedTuple):
    """The solve's static configuration (the custom JVPs' non-differentiable argument):
    the pieces, and the coarser pieces of Newton's slope."""

    pieces: tuple[Piece, ...]
    solver: SpatialSolver
    kink: bool
    slope_pieces: tuple[Piece, ...]

    @classmethod
    def of(cls, pieces, solver: SpatialSolver, kink: bool):
        slope = pieces
        if solver.jacobian_steps is not None and solver.jacobian_steps < solver.steps:
            ratio = solver.jacobian_steps / solver.steps
            slope = tuple(p._replace(steps=max(1, math.ceil(p.steps * ratio - 1e-9))) for p in pieces)
        return cls(pieces, solver, kink, slope)


def _outputs(x0, params, static: _Static):
    """Integrate from the base wrench: `((residual, p, R, samples), ok)`."""
    robot, rod, tensions, loads = params
    residual, p, R, ok, samples = _integrate(x0, robot, rod, tensions, loads, static.pieces,
                                             static.solver, static.kink)
    samples = tuple(samples[j] for j in sorted(samples))
    return (residual, p, R, samples), ok


def _residual_and_slope(x0, params, static):
    """The residual and Newton's 6×6 slope in the base wrench: the Jacobian of the
    residual integrated on the coarser `slope_pieces` (by `jacobian_solver`, if set),
    from one vmapped forward-mode pass. Its error only slows Newton's convergence (from
    quadratic to fast linear; the residual itself is exact), and it costs a fraction of
    the exact one. With `jacobian_steps=None` and no `jacobian_solver` the slope is
    exact and the primal is shared with it."""
    if static.slope_pieces == static.pieces and static.solver.jacobian_solver is None:

        def residual(x):
            r = _outputs(x, params, static)[0][0]
            return r, r

        J, r = jax.jacfwd(residual, has_aux=True)(x0)
        return r, J
    r = _outputs(x0, params, static)[0][0]
    coarse = static._replace(pieces=static.slope_pieces)
    if static.solver.jacobian_solver is not None:
        coarse = coarse._replace(solver=eqx.tree_at(lambda v: v.ode_solver, static.solver,
                                                    static.solver.jacobian_solver))
    J = jax.jacfwd(lambda x: _outputs(x, params, coarse)[0][0])(x0)
    return r, J


@ft.partial(jax.custom_jvp, nondiff_argnums=(2,))
def _newton_residual(x0, params, static):
    return _outputs(x0, params, static)[0][0]


def _newton_residual_jvp(static, primals, tangents):
    """Newton linearises the residual in the base wrench once per iteration: this rule
    makes that one vmapped pass (value and Jacobian), so that the linear map left to
    Newton is a 6×6 matrix product. Parameter tangents (never from Newton) cost one
    more forward pass."""
    x0, params = primals
    x_dot, params_dot = tangents
    r, J = _residual_and_slope(x0, params, static)
    r_dot = J @ _instantiate(x_dot, x0)
    if not all(isinstance(t, SymbolicZero) for t in jax.tree_util.tree_leaves(
            params_dot, is_leaf=lambda t: isinstance(t, SymbolicZero))):
        _, r_p = jax.jvp(lambda p: _outputs(x0, p, static)[0][0], (params,),
                         (_instantiate(params_dot, params),))
        r_dot = r_dot + r_p
    return r, r_dot


_newton_residual.defjvp(_newton_residual_jvp, symbolic_zeros=True)


def _approximate_slope(solver: SpatialSolver) -> bool:
    return (solver.jacobian_steps is not None or solver.jacobian_solver is not None
            or not isinstance(solver.root_finder, optx.Newton))


def _exact_newton(solver: SpatialSolver) -> SpatialSolver:
    """The same solver with Newton on the exact slope and the root finder's tolerances."""
    finder = solver.root_finder
    newton = optx.Newton(rtol=getattr(finder, "rtol", 1e-10), atol=getattr(finder, "atol", 1e-10))
    return dataclasses.replace(solver, jacobian_steps=None, jacobian_solver=None, root_finder=newton)


def _root(static: _Static, params, guess):
    """The root find on the base wrench, retried by exact Newton where an approximate
    slope failed (`SpatialSolver.retry_exact`): `(x*, optx result, num_steps)`."""
    x, result, num_steps = _root_find(static, params, guess)
    if not (static.solver.retry_exact and _approximate_slope(static.solver)):
        return x, result, num_steps
    exact = _Static.of(static.pieces, _exact_newton(static.solver), static.kink)

    def retry(carry):
        _, _, steps, failed = carry
        # Everything the retry computes depends on the loop-invariant params and guess
        # alone: tied to the carry here, or XLA's loop-invariant code motion hoists the
        # exact slope at the guess out of the loop and runs it on every call (4.8× the
        # cost of a vmapped solve that never retries).
        arrays, rest = eqx.partition((params, guess), eqx.is_array)
        arrays, _ = jax.lax.optimization_barrier((arrays, failed))
        p, g = eqx.combine(arrays, rest)
        x, result, more = _root_find(exact, p, g)
        return x, result, steps + more, jnp.zeros((), bool)

    # A while loop, not a cond: vmapped, a cond would run the retry for every lane, a
    # while loop only while some lane needs it (and never where none failed).
    failed = result != optx.RESULTS.successful
    x, result, num_steps, _ = jax.lax.while_loop(lambda c: c[3], retry, (x, result, num_steps, failed))
    return x, result, num_steps


def _root_find(static: _Static, params, guess):
    """Newton (or `root_finder`) on the base wrench: `(x*, optx result, num_steps)`."""
    sol = optx.root_find(
        lambda x, p: _newton_residual(x, p, static),
        static.solver.root_finder,
        guess,
        params,
        max_steps=static.solver.max_newton_steps,
        throw=False,
    )
    return sol.value, sol.result, sol.stats["num_steps"]


@ft.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _base_wrench(static: _Static, params, guess):
    """`(x*, newton_result, num_steps)`: the root alone, differentiated by the implicit
    function theorem (so that the rule of `_solve_at_root`, which uses x*, is itself
    differentiable: second derivatives, `jax.grad` of a function of J and C)."""
    return _root(static, params, guess)


def _base_wrench_jvp(static, primals, tangents):
    params, guess = primals
    params_dot, _ = tangents
    x, result, num_steps = _base_wrench(static, params, jax.lax.stop_gradient(guess))
    _, (x_dot, _) = _tangents_at(static, params, params_dot, x)
    return (x, result, num_steps), (x_dot, *_float0((result, num_steps)))


_base_wrench.defjvp(_base_wrench_jvp, symbolic_zeros=True)


@ft.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _solve_at_root(static: _Static, params, guess):
    """`(x*, (residual, p, R, samples), ok, newton_result, num_steps)`: the root and the
    rod integrated at it. Differentiated by the implicit function theorem."""
    x, result, num_steps = _base_wrench(static, params, guess)
    outputs, ok = _outputs(x, params, static)
    return x, outputs, ok, result, num_steps


def _is_zero(t):
    return isinstance(t, SymbolicZero)


def _all_zero(tree):
    return all(_is_zero(t) for t in jax.tree_util.tree_leaves(tree, is_leaf=_is_zero))


def _tangents_at(static, params, params_dot, x):
    r"""The implicit function theorem at the root $x^*$ of $r(x, \theta) = 0$:
    $\dot x = -r_x^{-1} r_\theta \dot\theta$, and every output $y(x, \theta)$ moves by
    $y_\theta\dot\theta + y_x \dot x$. Returns `((outputs, ok), (x_dot, outputs_dot))`.

    The slopes in $x$ and in the tensions come from one vmapped forward pass (10
    directions for four tendons), computed once whatever the number of tangent
    directions (a Jacobian's columns are then matrix products); the tip force and
    moment enter only the tip's boundary condition ($r_F = -[I; 0]$, $r_M = -[0; I]$,
    nothing integrated depends on them), so their columns cost no integration; the
    robot's parameters, point forces and distributed loads (when differentiated) take
    one more forward pass. The rule is linear in $\dot\theta$ and differentiable again
    (reverse mode, higher orders: $x^*$ comes from `_base_wrench`, differentiable by the
    same rule), and never differentiates Newton's iterations."""
    robot, rod, tensions, loads = params
    robot_dot, rod_dot, tensions_dot, loads_dot = params_dot
    with_tensions = not _is_zero(tensions_dot)
    n = x.shape[0]

    def outputs(z):
        t = z[n:] if with_tensions else tensions
        out, ok = _outputs(z[:n], (robot, rod, t, loads), static)
        return out, (out, ok)

    z = jnp.concatenate([x, tensions]) if with_tensions else x
    slopes, (out, ok) = jax.jacfwd(outputs, has_aux=True)(z)
    out_x = jax.tree_util.tree_map(lambda y: y[..., :n], slopes)
    out_p = jax.tree_util.tree_map(jnp.zeros_like, out)
    if with_tensions:
        out_p = jax.tree_util.tree_map(lambda acc, y: acc + y[..., n:] @ tensions_dot, out_p, slopes)
    # Everything else that is differentiated (the robot's parameters, point forces, the
    # distributed load): one forward pass.
    if not _all_zero((robot_dot, rod_dot, loads_dot.point_forces, loads_dot.distributed)):
        dot = (robot_dot, rod_dot, jnp.zeros_like(tensions),
               loads_dot._replace(force=jnp.zeros_like(loads.force), moment=jnp.zeros_like(loads.moment)))
        _, o = jax.jvp(lambda p: _outputs(x, p, static)[0], (params,), (_instantiate(dot, params),))
        out_p = jax.tree_util.tree_map(jnp.add, out_p, o)
    # The tip force and moment: the residual is [R n_b - F; R m_b - M] at the tip.
    if not (_is_zero(loads_dot.force) and _is_zero(loads_dot.moment)):
        tip = [jnp.zeros(3, x.dtype) if _is_zero(t) else t for t in (loads_dot.force, loads_dot.moment)]
        out_p = (out_p[0] - jnp.concatenate(tip), *out_p[1:])
    x_dot = -jnp.linalg.solve(out_x[0], out_p[0])
    out_dot = jax.tree_util.tree_map(lambda yp, yx: yp + yx @ x_dot, out_p, out_x)
    return (out, ok), (x_dot, out_dot)


def _solve_at_root_jvp(static, primals, tangents):
    params, guess = primals
    params_dot, _ = tangents
    x, result, num_steps = _base_wrench(static, params, jax.lax.stop_gradient(guess))
    (out, ok), (x_dot, out_dot) = _tangents_at(static, params, params_dot, x)
    primal = (x, out, ok, result, num_steps)
    return primal, (x_dot, out_dot, *_float0((ok, result, num_steps)))


_solve_at_root.defjvp(_solve_at_root_jvp, symbolic_zeros=True)


def _float0(xs):
    return tuple(jax.tree_util.tree_map(lambda x: np.zeros(jnp.shape(x), dtype=jax.dtypes.float0), x) for x in xs)


def solve(robot: SpatialTendonRobot, tensions, loads: Loads, pieces, *, guess=None,
          num_samples: int = 0, sample_s=None, throw: bool = False) -> SpatialRodSolution:
    """Shoot on the base wrench (not jitted here: `SpatialTendonRobot.solve` is)."""
    static = _Static.of(pieces, robot.solver, robot.kink_forces)
    rod = robot.rod_data()
    bare = robot.without_solver()
    default = initial_guess(bare, rod, tensions, loads, pieces)
    guess = default if guess is None else jnp.where(jnp.isnan(guess), default, guess)
    guess = jax.lax.stop_gradient(guess)
    x0, (residual, p, R, samples), ok, newton, num_steps = _solve_at_root(static, (bare, rod, tensions, loads), guess)
    result = RESULTS.where(
        newton == optx.RESULTS.successful,
        RESULTS.successful,
        RESULTS.where(
            newton == optx.RESULTS.nonlinear_max_steps_reached,
            RESULTS.newton_max_steps_reached,
            RESULTS.newton_failed,
        ),
    )
    result = RESULTS.where(ok, result, RESULTS.integration_failed)
    finite = jnp.all(jnp.isfinite(p)) & jnp.all(jnp.isfinite(R)) & jnp.all(jnp.isfinite(x0))
    positions = rotations = None
    if num_samples:
        positions = jnp.stack([q for q, _ in samples])
        rotations = jnp.stack([Rs for _, Rs in samples])
        finite = finite & jnp.all(jnp.isfinite(positions))
    result = RESULTS.where(finite, result, RESULTS.nonfinite)
    failed = result != RESULTS.successful
    p = jnp.where(failed, jnp.nan, p)
    R = jnp.where(failed, jnp.nan, R)
    if positions is not None:
        positions = jnp.where(failed, jnp.nan, positions)
        rotations = jnp.where(failed, jnp.nan, rotations)
    if throw:
        p = result.error_if(p, failed)
    return SpatialRodSolution(
        position=p,
        rotation=R,
        base_wrench=x0,
        residual=residual,
        result=result,
        num_steps=num_steps,
        s=sample_s,
        positions=positions,
        rotations=rotations,
    )


def pose_tangent(p, R, dp, dR):
    """A pose derivative in the tangent `[δp; δφ]` with δR = δφ^ R (SPATIAL.md §4):
    `dp` (3, k), `dR` (3, 3, k) -> (6, k)."""
    dphi = jax.vmap(lambda W: vee(W @ R.T), in_axes=2, out_axes=1)(dR)
    return jnp.concatenate([dp, dphi], axis=0)

