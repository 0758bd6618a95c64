r"""The spatial rod's equations: the Cosserat-rod statics of a tendon-driven robot
with general tendon routing (Rucker & Webster, IEEE T-RO 2011), written out for XLA.

- The state along the backbone is $(p, R, n_b, m_b)$: position, orientation (body to
  world) and the internal force and moment in the body frame; the shooting method's
  six unknowns are the base wrench $(n(0), m(0))$ (world = body at the base).
  Strains come from the constitutive law, $u = K_{bt}^{-1} m_b$ and, for the
  extensible rod, $v = e_3 + K_{se}^{-1} n_b$ (Kirchhoff: $v \equiv e_3$).
- The tendons' distributed loads make the strain rates solve a linear system (3×3
  for Kirchhoff, 6×6 by its Schur complement otherwise), written out with
  closed-form 3×3 inverses so that XLA fuses a whole stage.
- Each piece between cuts (`_layout`) is integrated over a normalised arc length by
  a fixed-step Runge--Kutta method (`fixed_step_solve`). At a cut the internal
  wrench jumps by the tendon's end force, the point load and (by default) the kink
  forces of the continuing tendons, a small implicit equation solved by Newton
  in-line.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import jaxlie
from jaxtyping import Array

from ..core import standard_promotion
from ..numerics import cross, fixed_step_solve, hat, inv3, mat_mat, mat_t_vec, mat_vec
from ._layout import Cut, Piece, groups
from ._loads import ForceDensity
from ._solver import SpatialSolver

if TYPE_CHECKING:
    from ._robot import SpatialTendonRobot

_E3 = (0.0, 0.0, 1.0)


class RodData(eqx.Module):
    """What the vector field needs of the robot, precomputed once per solve."""

    K_se: Array
    K_bt: Array
    K_se_inv: Array
    K_bt_inv: Array
    u_star: Array  # the precurvature (body frame, 1/m): m_b = K_bt (u − u*)
    routings: tuple
    kirchhoff: bool = eqx.field(static=True)

    def strains(self, n_b, m_b):
        e3 = jnp.asarray(_E3, dtype=m_b.dtype)
        u = self.u_star + self.K_bt_inv @ m_b
        v = e3 if self.kirchhoff else e3 + self.K_se_inv @ n_b
        return v, u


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
    $A_i = k_i(|\dot p_i|^2 I - \dot p_i \dot p_i^T)$, $k_i = \tau_i/|\dot p_i|^3$:
    per tendon `r`, `pd` (k, 3), `k`, `n2` (k,); summed `H`, `a`, `b`."""

    r: Array
    pd: Array
    k: Array
    n2: Array
    H: Array
    a: Array
    b: Array

    def A_times(self, x):
        """A_i x for each tendon (k, 3), x (k, 3) or (3,)."""
        x = jnp.broadcast_to(x, self.pd.shape)
        return self.k[:, None] * (self.n2[:, None] * x - self.pd * jnp.sum(self.pd * x, -1, keepdims=True))

    def G_times(self, x):
        """G x = Σ −A_i (r_i × x)."""
        return -jnp.sum(self.A_times(cross(self.r, x)), axis=0)

    def GT_times(self, y):
        """Gᵀ y = Σ r_i × (A_i y)."""
        return jnp.sum(cross(self.r, self.A_times(y)), axis=0)

    def A(self):
        eye = jnp.eye(3, dtype=self.k.dtype)
        return jnp.sum(self.k[:, None, None] * (self.n2[:, None, None] * eye[None]
                                                 - self.pd[:, :, None] * self.pd[:, None, :]), axis=0)

    def G(self):
        """G = Σ −A_i r̂_i, as a matrix (its columns G e_j)."""
        eye = jnp.eye(3, dtype=self.k.dtype)
        return jnp.stack([self.G_times(eye[j]) for j in range(3)], axis=-1)


def _tendon_terms(rod: RodData, tensions, active, s, u, v) -> _TendonLoads:
    """The active tendons' loads at `s`, all at once."""
    r, dr, ddr = _routing_stack(rod, active, s)
    tau = jnp.stack([tensions[i] for i in active])
    pd = cross(u[None], r) + v[None]  # (k, 3)
    if dr is not None:
        pd = pd + dr
    n2 = jnp.sum(pd * pd, axis=-1)
    k = tau / (n2 * jnp.sqrt(n2))
    w = cross(u[None], pd)
    if dr is not None:
        w = w + cross(u[None], dr) + ddr
    a_k = k[:, None] * (n2[:, None] * w - pd * jnp.sum(pd * w, -1, keepdims=True))
    # H_i = -r̂ A_i r̂ = k n2 (|r|² I - r rᵀ) - k c cᵀ with c = r × ṗ.
    c = cross(r, pd)
    eye = jnp.eye(3, dtype=u.dtype)
    r2 = jnp.sum(r * r, axis=-1)
    kn2 = (k * n2)[:, None, None]
    H = jnp.sum(kn2 * (r2[:, None, None] * eye[None] - r[:, :, None] * r[:, None, :])
                - k[:, None, None] * c[:, :, None] * c[:, None, :], axis=0)
    return _TendonLoads(r, pd, k, n2, H, a_k.sum(0), cross(r, a_k).sum(0))


def _vector_field(sigma, state, args):
    """d/dσ of `(p, R, n_b, m_b)` on a piece `[s0, s0 + ell]` (σ ∈ [0, 1])."""
    ell, s0, rod, tensions, f_world, density, active = args
    _, R, n_b, m_b = state
    s = s0 + ell * sigma
    if density is not None:
        f_world = f_world + density.at(s)
    e3 = jnp.asarray(_E3, dtype=m_b.dtype)
    u = rod.u_star + mat_vec(rod.K_bt_inv, m_b)
    v = e3 if rod.kirchhoff else e3 + mat_vec(rod.K_se_inv, n_b)
    f_b = mat_t_vec(R, f_world)
    t = _tendon_terms(rod, tensions, active, s, u, v)
    if rod.kirchhoff:
        c = -cross(u, m_b) - cross(e3, n_b) - t.b
        du = mat_vec(inv3(rod.K_bt + t.H), c)
        dn = -cross(u, n_b) - t.G_times(du) - t.a - f_b
    else:
        G = t.G()
        d = -cross(u, n_b) - f_b - t.a
        c = -cross(u, m_b) - cross(v, n_b) - t.b
        P_inv = inv3(rod.K_se + t.A())
        PiG = mat_mat(P_inv, G)
        Pid = mat_vec(P_inv, d)
        du = mat_vec(inv3(rod.K_bt + t.H - mat_mat(G.T, PiG)), c - mat_vec(G.T, Pid))
        dv = Pid - mat_vec(PiG, du)
        dn = mat_vec(rod.K_se, dv)
    dm = mat_vec(rod.K_bt, du)
    return (ell * mat_vec(R, v), ell * mat_mat(R, hat(u)), ell * dn, ell * dm)


_TERM = dfx.ODETerm(_vector_field)


@eqx.filter_jit
def _integrate_piece(ode_solver, steps, state, args, save_steps=False):
    return fixed_step_solve(ode_solver, _TERM, state, args, steps, save_steps=save_steps)


def _unit(x):
    return x / jnp.sqrt(x @ x)


def _tendon_direction(rod, i, s, u, v):
    r, dr, _ = rod.routings[i](s)
    return r, _unit(cross(u, r) + dr + v)


def _jump(state, s, rod, tensions, cut: Cut, point_world, moment_world, kink: bool, iterations: int,
          after=None):
    """The state just past a cut: the wrench minus the terminating tendons' end forces,
    the point loads and (with `kink`) the continuing tendons' kink forces. `tensions`
    are the tendons' tensions before the cut; at a disc, `after` those past it: each
    continuing tendon's drop pulls on the disc like an ending of that much tension,
    along the tendon, and the rest continues (and kinks)."""
    p, R, n_b, m_b = state
    v, u = rod.strains(n_b, m_b)
    dn = jnp.zeros_like(n_b)
    dm = jnp.zeros_like(m_b)
    drops = cut.disc and after is not None
    for k in cut.ending:
        r, t = _tendon_direction(rod, k, s, u, v)
        P = -tensions[k] * t
        dn, dm = dn + P, dm + cross(r, P)
    if drops:
        for k in cut.continuing:
            r, t = _tendon_direction(rod, k, s, u, v)
            P = -(tensions[k] - after[k]) * t
            dn, dm = dn + P, dm + cross(r, P)
        tensions = after
    if point_world is not None:
        dn = dn + R.T @ point_world
    if moment_world is not None:
        dm = dm + R.T @ moment_world
    w1 = jnp.concatenate([n_b - dn, m_b - dm])
    # A Kirchhoff rod's strains jump only with its moment: a point force alone leaves the
    # continuing tendons' directions (and so their kink forces) unchanged.
    strains_jump = cut.ending or drops or moment_world is not None or not rod.kirchhoff
    if kink and cut.continuing and iterations > 0 and not cut.tip and strains_jump:
        before = [_tendon_direction(rod, i, s, u, v) for i in cut.continuing]

        def g(w):
            v_, u_ = rod.strains(w[:3], w[3:])
            kn = jnp.zeros_like(n_b)
            km = jnp.zeros_like(m_b)
            for i, (r, t_minus) in zip(cut.continuing, before):
                K = tensions[i] * (_tendon_direction(rod, i, s, u_, v_)[1] - t_minus)
                kn, km = kn + K, km + cross(r, K)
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
    density: ForceDensity | None = None  # a force density along the backbone (N/m, world)


def _piece_tensions(robot, tensions, piece):
    """The tendons' tensions along a piece and past its cut: each disc passed keeps
    e^(−μ) of a tendon's tension (μ = `disc_friction`)."""
    if not robot.discs:
        return tensions, tensions
    mu = robot.disc_friction.astype(tensions.dtype)
    after = piece.discs_passed + (1 if piece.cut.disc else 0)
    return tensions * jnp.exp(-mu * piece.discs_passed), tensions * jnp.exp(-mu * after)


def _step_ends(s0, stop, steps):
    """The arc lengths where each of a piece's `steps` fixed steps ends (…, steps)."""
    k = jnp.arange(1, steps + 1, dtype=jnp.result_type(s0, stop))
    return s0[..., None] + (stop - s0)[..., None] * k / steps


def integrate(x0, robot: SpatialTendonRobot, rod: RodData, tensions, loads: Loads,
              pieces: tuple[Piece, ...], solver: SpatialSolver, kink: bool, R0=None, path: bool = False):
    """Integrate from the base wrench `x0` (and base orientation `R0`, default I);
    returns `(residual, p, R, ok, samples)`, and with `path` also `(s, Rs)`: the
    orientation at the base and after every integration step (the conjugate-point
    test's samples)."""
    dtype = x0.dtype
    state = (jnp.zeros(3, dtype), jnp.eye(3, dtype=dtype) if R0 is None else R0, x0[:3], x0[3:])
    ok = jnp.array(True)
    samples = {}
    path_s, path_R = [jnp.zeros((1,), dtype)], [state[1][None]]  # with `path`: the samples so far

    def trace(s0, stop, steps, Rs):
        if path:
            path_s.append(jnp.reshape(_step_ends(s0, stop, steps), (-1,)))
            path_R.append(jnp.reshape(Rs, (-1, 3, 3)))
    zero = jnp.zeros(3, dtype)

    def point_at(cut):
        return sum(loads.point_forces[j] for j in cut.loads) if cut.loads else None

    def stop_of(piece):
        return robot.length if piece.end is None else jnp.asarray(piece.end, dtype)

    for group in groups(pieces):
        last = group[-1]
        if len(group) > 1:
            # A run of uniform pieces: one scan, a point force (maybe 0) at each inner
            # cut; the last piece's cut (zero force in the scan) is applied below.
            template = group[0]
            starts = jnp.asarray([q.start for q in group], dtype)
            stops = jnp.stack([stop_of(q) for q in group]).astype(dtype)
            points = jnp.stack([zero if q is last or point_at(q.cut) is None else point_at(q.cut)
                                for q in group])
            xs = (starts, stops, points)
            if robot.discs:  # each piece's own tensions (a rod without discs traces what it did before)
                xs = xs + tuple(jnp.stack(t) for t in zip(*(_piece_tensions(robot, tensions, q) for q in group)))

            def body(carry, xs, template=template):
                state, ok = carry
                s0, stop, point, *piece_tensions = xs
                t_before, t_after = piece_tensions if piece_tensions else (tensions, tensions)
                args = (stop - s0, s0, rod, t_before, loads.distributed, loads.density, template.active)
                state, piece_ok, *ys = _integrate_piece(solver.ode_solver, template.steps, state, args, path)
                jumped = _jump(state, stop, rod, t_before, template.cut, point, None, kink, solver.kink_iterations,
                               t_after)
                # the state at the piece's end, before its cut (and every step's orientation)
                return (jumped, ok & piece_ok), (state, ys[0][1] if path else None)

            (_, ok_group), (ends, Rs) = jax.lax.scan(body, (state, ok), xs)
            trace(starts, stops, template.steps, Rs)
            ok = ok & ok_group
            state = jax.tree_util.tree_map(lambda x: x[-1], ends)  # the last piece's end, before its cut
            ps, Rs = ends[0], ends[1]
            for k, q in enumerate(group):
                for j in q.cut.samples:
                    samples[j] = (ps[k], Rs[k])
        else:
            s0 = jnp.asarray(last.start, dtype)
            args = (stop_of(last) - s0, s0, rod, _piece_tensions(robot, tensions, last)[0], loads.distributed, loads.density,
                    last.active)
            state, piece_ok, *ys = _integrate_piece(solver.ode_solver, last.steps, state, args, path)
            trace(s0, stop_of(last), last.steps, ys[0][1] if path else None)
            ok = ok & piece_ok
            for j in last.cut.samples:
                samples[j] = (state[0], state[1])
        cut = last.cut
        point = point_at(cut)
        moment = None
        if cut.tip:
            point = loads.force if point is None else point + loads.force
            moment = loads.moment
        t_before, t_after = _piece_tensions(robot, tensions, last)
        state = _jump(state, stop_of(last), rod, t_before, cut, point, moment, kink, solver.kink_iterations,
                      t_after)
    p, R, n_b, m_b = state
    residual = jnp.concatenate([R @ n_b, R @ m_b])
    if path:
        return residual, p, R, ok, samples, (jnp.concatenate(path_s), jnp.concatenate(path_R))
    return residual, p, R, ok, samples


def initial_guess(robot: SpatialTendonRobot, rod: RodData, tensions, loads: Loads, pieces):
    r"""The base wrench of the rod's global balance evaluated on
    the shape it takes under the tendons alone, approximated as constant curvature on
    each piece, $u = u^* + K_{bt}^{-1}\sum_{\text{active}} \tau_i\, e_3 \times r_i$ (exact
    for straight tendons; for other routings $r_i$ at the piece's start). Exact for
    straight tendons without external load or precurvature, first order in the load
    otherwise."""
    dtype = tensions.dtype
    e3 = jnp.asarray(_E3, dtype=dtype)
    with standard_promotion():
        T = jaxlie.SE3.from_rotation_and_translation(jaxlie.SO3.identity(), jnp.zeros(3, dtype))
    f = loads.distributed
    n0 = jnp.zeros(3, dtype)
    m0 = jnp.zeros(3, dtype)
    zero_strain = (e3, jnp.zeros(3, dtype))
    for i in range(len(rod.routings)):
        r, t = _tendon_direction(rod, i, jnp.zeros((), dtype), zero_strain[1], e3)
        n0 = n0 - tensions[i] * t
        m0 = m0 - tensions[i] * cross(r, t)
    for piece in pieces:
        s0 = jnp.asarray(piece.start, dtype)
        stop = robot.length if piece.end is None else jnp.asarray(piece.end, dtype)
        ell = stop - s0
        m_b = jnp.zeros(3, dtype)
        piece_tensions = tensions
        if robot.discs:
            piece_tensions = tensions * jnp.exp(-robot.disc_friction.astype(dtype) * piece.discs_passed)
        for i in piece.active:
            r = rod.routings[i](s0)[0]
            m_b = m_b + piece_tensions[i] * cross(e3, r)
        u = rod.u_star + rod.K_bt_inv @ m_b
        twist = jnp.concatenate([e3, u])
        with standard_promotion():
            p_start = T.translation()
            p_mid = (T @ jaxlie.SE3.exp(twist * ell / 2)).translation()
            T = T @ jaxlie.SE3.exp(twist * ell)
            p_end = T.translation()
        # ∫ f ds and ∫ p × f ds over the piece (Simpson's rule; a density's ∫ f ds exactly).
        n0 = n0 + f * ell
        m0 = m0 + cross(ell * (p_start + 4 * p_mid + p_end) / 6, f)
        if loads.density is not None:
            d = loads.density
            n0 = n0 + d.integral(s0, stop)
            m0 = m0 + ell / 6 * (cross(p_start, d.at(s0)) + 4 * cross(p_mid, d.at(s0 + ell / 2))
                                 + cross(p_end, d.at(stop)))
        for j in piece.cut.loads:
            P = loads.point_forces[j]
            n0, m0 = n0 + P, m0 + cross(p_end, P)
        if piece.cut.tip:
            n0 = n0 + loads.force
            m0 = m0 + loads.moment + cross(p_end, loads.force)
    return jnp.concatenate([n0, m0])
