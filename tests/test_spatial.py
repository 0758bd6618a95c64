"""The spatial tendon robot (contforce.spatial) against independent answers: closed-form
arcs, the planar model, a SciPy solution written in tests/spatial_reference.py, global
force and moment balance, central differences."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

import contforce as cf
import spatial_reference as ref
from contforce.spatial import SpatialSolver, SpatialTendonRobot, Tendon, two_segment_tendons

pytestmark = pytest.mark.xdist_group("spatial")  # one worker: the tests share compilations

L = 0.242
RHO = 0.008
DEFAULT = SpatialTendonRobot()
TWO_SEGMENT = SpatialTendonRobot(tendons=two_segment_tendons())
# TWO_SEGMENT's structure (one compiled program) with a residual curvature and twist
TWO_SEGMENT_PRECURVED = SpatialTendonRobot(tendons=two_segment_tendons(), precurvature=(2.0, -1.5, 0.8))
HELIX_TENDONS = (Tendon.helical(RHO, 0.0, 10.0), Tendon.straight([0.0, RHO]),
                 Tendon.helical(RHO, math.pi, 10.0), Tendon.straight([0.0, -RHO]))
GRAVITY = (0.0, -9.81, 0.0)
HELIX_EXT = SpatialTendonRobot(tendons=HELIX_TENDONS, density=7800.0, gravity=GRAVITY, kirchhoff=False)
POINT_AT = 0.1
POINT = np.array([0.02, 0.01, -0.03])
# Two point forces along the body (N, world), the first at POINT_AT.
POINTS = ((POINT_AT, POINT), (0.17, np.array([-0.015, 0.025, 0.01])))
# A force density on three Gaussians (N/m, world), beside the point force.
DENSITY_CENTRES, DENSITY_WIDTH = (0.05, 0.12, 0.2), 0.04
DENSITY = np.array([[0.2, -0.1, 0.05], [0.0, 0.15, 0.0], [-0.1, 0.0, 0.1]])

TAU4 = np.array([2.0, 0.7, 0.3, 1.1])
TAU6 = np.array([1.5, 0.2, 0.4, 0.3, 1.2, 0.1])
F = np.array([0.06, -0.04, 0.03])
M = np.array([0.002, -0.001, 0.003])


def solve(robot, tau, force, moment, points=False, density=None):
    """Every call of a robot with the same structure, so that each compiles once (with
    `points`, a point force and a force density, zero unless given)."""
    kw = {}
    if points:
        coefficients = np.zeros((len(DENSITY_CENTRES), 3)) if density is None else density
        kw = dict(point_forces=[(at, jnp.asarray(P)) for at, P in POINTS], sample_at=tuple(at for at, _ in POINTS),
                  density=cf.spatial.ForceDensity(DENSITY_CENTRES, DENSITY_WIDTH, jnp.asarray(coefficients)))
    return robot.solve(jnp.asarray(tau, float), jnp.asarray(force, float), jnp.asarray(moment, float), **kw)


def rotation_angle(R1, R2):
    return np.linalg.norm(Rotation.from_matrix(np.asarray(R1) @ np.asarray(R2).T).as_rotvec())


def straight_angles(robot):
    return [np.asarray(t.routing.offset) for t in robot.tendons]


# ---------------------------------------------------------------------------------------
# Closed forms


def arcs(robot, tau):
    """The unloaded Kirchhoff rod with straight tendons: constant curvature
    u = K_bt⁻¹ Σ τ_i e3 × r_i on each piece, composed by the SE(3) exponential."""
    Kbt = np.asarray(robot.K_bt)
    ends = sorted({L if t.end is None else t.end for t in robot.tendons})
    T = np.eye(4)
    start = 0.0
    for stop in ends:
        m = np.zeros(3)
        for t, tk in zip(robot.tendons, tau):
            if (L if t.end is None else t.end) >= stop - 1e-12:
                x, y = np.asarray(t.routing.offset)
                m += tk * np.cross([0, 0, 1.0], [x, y, 0.0])
        u = np.linalg.solve(Kbt, m)
        twist = np.zeros((4, 4))
        twist[:3, :3] = ref.hat(u)
        twist[:3, 3] = [0, 0, 1.0]
        T = T @ scipy.linalg.expm(twist * (stop - start))
        start = stop
    return T[:3, 3], T[:3, :3]


def test_the_spatial_scenarios_are_the_documented_ones():
    """docs/models.md, written out here: test 1's tension sweep and force jump;
    test 2's force growing 2 mN per step along the unloaded tip tangent (the closed-
    form arc) to 100 mN at t = 49."""
    s1 = cf.spatial_test1()
    for t in (0, 33, 99):
        np.testing.assert_allclose(np.asarray(s1.tau[t]), [1.5 * (1 - t / 99), 0.5, 1.5 * t / 99, 0.5], rtol=1e-15)
    np.testing.assert_array_equal(np.asarray(s1.F[:10]), 0.0)
    np.testing.assert_allclose(np.asarray(s1.F[10:]), np.tile([0.03, 0.02, -0.01], (90, 1)), rtol=1e-15)
    s2 = cf.spatial_test2(DEFAULT)
    tangent = arcs(DEFAULT, [1.5, 0.5, 0.2, 0.5])[1][:, 2]
    np.testing.assert_array_equal(np.asarray(s2.tau), np.tile([1.5, 0.5, 0.2, 0.5], (100, 1)))
    for t, magnitude in ((0, 2e-3), (24, 50e-3), (49, 0.1), (50, 0.1), (99, 0.1)):
        np.testing.assert_allclose(np.asarray(s2.F[t]), magnitude * tangent, rtol=1e-9, atol=1e-15)
    assert s1.name == "spatial-test1" and s2.name == "spatial-test2"


@pytest.mark.parametrize("robot, tensions", [
    (DEFAULT, [[1.0, 0.0, 0.0, 0.0], [0.0, 2.5, 0.0, 0.7], [3.0, 3.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]),
    (TWO_SEGMENT, [TAU6, [3.0, 0.0, 0.0, 0.0, 0.0, 3.0]]),
])
def test_unloaded_rod_is_constant_curvature_arcs(robot, tensions):
    for tau in tensions:
        sol = solve(robot, tau, np.zeros(3), np.zeros(3))
        p, R = arcs(robot, np.asarray(tau))
        assert sol.converged
        np.testing.assert_allclose(sol.position, p, rtol=0, atol=1e-9)
        assert rotation_angle(sol.rotation, R) < 1e-9


def test_a_precurved_rod_without_tension_is_a_helix():
    """Slack tendons, no load: the rod keeps its precurvature u* everywhere, the tip is
    the SE(3) exponential of the twist [e3; u*] over L (a helix)."""
    u_star = np.array([3.0, -2.0, 5.0])
    robot = SpatialTendonRobot(precurvature=u_star)  # DEFAULT's structure: one compiled program
    sol = solve(robot, np.zeros(4), np.zeros(3), np.zeros(3))
    twist = np.zeros((4, 4))
    twist[:3, :3] = ref.hat(u_star)
    twist[:3, 3] = [0, 0, 1.0]
    T = scipy.linalg.expm(twist * L)
    assert sol.converged
    np.testing.assert_allclose(sol.position, T[:3, 3], rtol=0, atol=1e-9)
    assert rotation_angle(sol.rotation, T[:3, :3]) < 1e-9
    np.testing.assert_allclose(sol.base_wrench, 0.0, atol=1e-12)


def test_planar_reduction():
    """The two-segment robot with only its 0° tendon (ending at L/2) and its 180°
    tendon (ending at L) pulled, both in the x–z plane, and an in-plane load: the planar
    robot with τ_planar = ρ (τ_0°, −τ_180°), planar (x, y, θ) = spatial (z, x,
    rotation about +y). (TWO_SEGMENT's structure: one compiled program.)"""
    planar = cf.PlanarTendonRobot()
    for tau, (fx, fz) in [([1.0, 0.5], (0.0, 0.0)), ([0.3, 2.0], (0.04, -0.02)), ([2.5, 0.0], (-0.05, 0.03))]:
        sol = solve(TWO_SEGMENT, [tau[0], 0.0, 0.0, 0.0, tau[1], 0.0], [fx, 0.0, fz], np.zeros(3))
        x, y, theta = np.asarray(planar.tip_pose(RHO * np.array([tau[0], -tau[1]]), jnp.array([fz, fx])))
        np.testing.assert_allclose([sol.position[2], sol.position[0], sol.position[1]], [x, y, 0.0], atol=1e-9)
        assert rotation_angle(sol.rotation, Rotation.from_rotvec([0, theta, 0]).as_matrix()) < 1e-9


# ---------------------------------------------------------------------------------------
# SciPy


def reference_rod(robot):
    tendons = []
    for t in robot.tendons:
        rt = t.routing
        if isinstance(rt, cf.spatial.HelicalRouting):
            fn = ref.helical(float(rt.offset), float(rt.phase), float(rt.rate))
        else:
            fn = ref.straight(*np.asarray(rt.offset))
        tendons.append((fn, t.end))
    return ref.RefRod(L, np.asarray(robot.K_se), np.asarray(robot.K_bt), tendons, kirchhoff=robot.kirchhoff,
                      f=np.asarray(robot.weight_per_length), kink=robot.kink_forces,
                      u_star=np.asarray(robot.precurvature))


@pytest.mark.parametrize("name, robot, tau, points", [
    ("straight", DEFAULT, TAU4, False),
    ("helical, two point forces, force density, gravity, extensible", HELIX_EXT, TAU4, True),
    ("two segments, precurved", TWO_SEGMENT_PRECURVED, TAU6, False),
])
def test_matches_scipy(name, robot, tau, points):
    sol = solve(robot, tau, F, M, points, DENSITY if points else None)
    assert sol.converged
    rod = reference_rod(robot)
    if points:  # the reference's own Gaussians: f(s) = weight + Σ c_k exp(−(s − μ_k)²/2w²)
        weight = rod.f
        rod.f = lambda s: weight + np.exp(-0.5 * ((s - np.array(DENSITY_CENTRES)) / DENSITY_WIDTH) ** 2) @ DENSITY
    # The reference's own root find, started 0.5 % away from contforce's base wrench.
    p, R, x = rod.solve(tau, F, M, POINTS if points else (), guess=1.005 * np.asarray(sol.base_wrench))
    np.testing.assert_allclose(sol.position, p, rtol=0, atol=1e-8)
    if points:  # the backbone where each point force acts
        np.testing.assert_allclose(sol.positions, [rod.cut_positions[at] for at, _ in POINTS], rtol=0, atol=1e-8)
    assert rotation_angle(sol.rotation, R) < 1e-8
    np.testing.assert_allclose(sol.base_wrench, x, rtol=0, atol=1e-8)


# ---------------------------------------------------------------------------------------
# Global balance


def balance_error(robot, sol, tau, force, moment, points=()):
    """n(0) and m(0) against F + ΣP − Σ τ_i t_i(0) and M + p(L) × F + Σ p_j × P_j −
    Σ τ_i r_i(0) × t_i(0) (no distributed load; `points` those of `solve`)."""
    x = np.asarray(sol.base_wrench)
    u = np.linalg.solve(np.asarray(robot.K_bt), x[3:])
    v = np.array([0, 0, 1.0]) if robot.kirchhoff else np.array([0, 0, 1.0]) + np.linalg.solve(np.asarray(robot.K_se), x[:3])
    n = np.array(force, float)
    m = np.array(moment, float) + np.cross(np.asarray(sol.position), force)
    for j, (_, P) in enumerate(points):
        n += P
        m += np.cross(np.asarray(sol.positions[j]), P)
    for t, tk in zip(robot.tendons, tau):
        r, dr, _ = (np.asarray(a) for a in t.routing(jnp.zeros(())))
        pd = np.cross(u, r) + dr + v
        tt = pd / np.linalg.norm(pd)
        n -= tk * tt
        m -= tk * np.cross(r, tt)
    return np.abs(x[:3] - n).max(), np.abs(x[3:] - m).max()


def test_global_balance_closes():
    # HELIX_EXT's structure (one compiled program) without its weight.
    helix = SpatialTendonRobot(tendons=HELIX_TENDONS, gravity=GRAVITY, kirchhoff=False)
    cases = [(DEFAULT, TAU4, ()), (helix, TAU4, POINTS), (TWO_SEGMENT, TAU6, ())]
    for robot, tau, points in cases:
        sol = solve(robot, tau, F, M, bool(points))
        dn, dm = balance_error(robot, sol, tau, F, M, points)
        assert dn < 1e-9 and dm < 1e-9, (robot.tendons, dn, dm)


@pytest.mark.slow  # the 2011 model's variant: a program of its own
def test_balance_needs_the_kink_forces():
    """Without the continuing tendons' kink forces (the 2011 model) a two-segment robot
    under a twisting load does not balance: the option changes the answer."""
    robot = SpatialTendonRobot(tendons=two_segment_tendons(), kink_forces=False)
    sol = solve(robot, TAU6, F, M)
    dn, dm = balance_error(robot, sol, TAU6, F, M)
    assert max(dn, dm) > 1e-7
    with_kinks = solve(TWO_SEGMENT, TAU6, F, M)
    assert np.abs(np.asarray(sol.position - with_kinks.position)).max() > 1e-8


# ---------------------------------------------------------------------------------------
# Derivatives


def pose_difference(sol_plus, sol_minus, R0, h):
    dp = (np.asarray(sol_plus.position) - np.asarray(sol_minus.position)) / (2 * h)
    dphi = np.asarray(cf.spatial.vee((np.asarray(sol_plus.rotation) - np.asarray(sol_minus.rotation)) @ R0.T)) / (2 * h)
    return np.concatenate([dp, dphi])


def test_jacobians_match_central_differences():
    _, _, J, C, _ = DEFAULT.tip_pose_and_jacobians(jnp.asarray(TAU4), jnp.asarray(F), jnp.asarray(M), load="wrench")
    assert J.shape == (6, 4) and C.shape == (6, 6)
    R0 = np.asarray(solve(DEFAULT, TAU4, F, M).rotation)
    wrench = np.concatenate([F, M])
    for k in range(4):
        e = np.zeros(4); e[k] = h = 1e-4
        fd = pose_difference(solve(DEFAULT, TAU4 + e, F, M), solve(DEFAULT, TAU4 - e, F, M), R0, h)
        np.testing.assert_allclose(J[:, k], fd, rtol=1e-6, atol=1e-9)
    for k in range(6):
        e = np.zeros(6); e[k] = h = 1e-5 if k < 3 else 1e-6
        wp, wm = wrench + e, wrench - e
        fd = pose_difference(solve(DEFAULT, TAU4, wp[:3], wp[3:]), solve(DEFAULT, TAU4, wm[:3], wm[3:]), R0, h)
        np.testing.assert_allclose(C[:, k], fd, rtol=1e-6, atol=1e-7)
    # Maxwell–Betti: with no tip moment every load (constant tensions, the tip force)
    # is conservative, so ∂p/∂F is symmetric; a world-fixed moment in 3-D is not.
    _, _, _, C0, _ = DEFAULT.tip_pose_and_jacobians(jnp.asarray(TAU4), jnp.asarray(F), jnp.zeros(3), load="wrench")
    Cpf = np.asarray(C0[:3, :3])
    np.testing.assert_allclose(Cpf, Cpf.T, rtol=0, atol=1e-9 * np.abs(Cpf).max())
    assert np.abs(np.asarray(C[:3, :3] - C[:3, :3].T)).max() > 1e-3 * np.abs(Cpf).max()


def test_model_interface():
    """As a `cf.AbstractForceModel`: the tip pose on R³ × SO(3) and `linearize` equal to
    `tip_pose_and_jacobians` (one compiled program: the wrench-estimating robot)."""
    tau = jnp.asarray(TAU4)
    assert (DEFAULT.num_actuators, DEFAULT.load_dim, DEFAULT.output_space.size, DEFAULT.output_space.dim) == (4, 3, 7, 6)
    model = DEFAULT.estimating("wrench")
    assert model.load_dim == 6 and model.load_names == ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    wrench = jnp.asarray(np.concatenate([F, M]))
    lin = model.linearize(tau, wrench)
    sol = solve(DEFAULT, TAU4, F, M)
    np.testing.assert_allclose(lin.value[:3], sol.position, rtol=0, atol=1e-15)
    q = np.asarray(lin.value[3:])
    np.testing.assert_allclose(Rotation.from_quat(np.r_[q[1:], q[0]]).as_matrix(), sol.rotation, atol=1e-12)
    _, _, J, C, _ = DEFAULT.tip_pose_and_jacobians(tau, jnp.asarray(F), jnp.asarray(M), load="wrench")
    np.testing.assert_allclose(lin.J, J, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(lin.C, C, rtol=1e-12, atol=1e-14)
    # The output space's residual of a nearby prediction is C δF to first order.
    dF = jnp.array([1e-5, -2e-5, 1e-5])
    pred = DEFAULT.predict(tau, jnp.asarray(F) + dF)  # the tip force model, moment-free
    base = DEFAULT.predict(tau, jnp.asarray(F))
    _, _, _, C0, _ = DEFAULT.tip_pose_and_jacobians(tau, jnp.asarray(F), jnp.zeros(3), load="wrench")
    r = DEFAULT.output_space.residual(pred.value, base.value)
    np.testing.assert_allclose(r, C0[:, :3] @ dF, rtol=1e-3, atol=1e-12)


def test_grad_equals_jacfwd_and_parameter_derivatives():
    """Reverse mode through the shooting solver (the implicit function theorem
    transposed) equals the forward-mode J and C, and differentiates the robot's
    parameters (checked on the length by central differences)."""
    w = jnp.array([0.3, -1.0, 0.5])

    def objective(length, tau, force):
        robot = SpatialTendonRobot(length=length)
        return w @ robot.solve(tau, force, jnp.asarray(M)).position

    g_len, g_tau, g_F = jax.grad(objective, argnums=(0, 1, 2))(jnp.asarray(L), jnp.asarray(TAU4), jnp.asarray(F))
    _, _, J, C, _ = DEFAULT.tip_pose_and_jacobians(jnp.asarray(TAU4), jnp.asarray(F), jnp.asarray(M), load="wrench")
    np.testing.assert_allclose(g_tau, w @ J[:3], rtol=1e-9)
    np.testing.assert_allclose(g_F, w @ C[:3, :3], rtol=1e-9)
    h = 1e-6
    plus = float(w @ solve(SpatialTendonRobot(length=L + h), TAU4, F, M).position)
    minus = float(w @ solve(SpatialTendonRobot(length=L - h), TAU4, F, M).position)
    np.testing.assert_allclose(g_len, (plus - minus) / (2 * h), rtol=1e-6)


@pytest.mark.slow
def test_second_derivatives_match_central_differences():
    """`jax.grad` of a function of J and C (a sensor design's objective) is exact: the
    implicit-function-theorem rule is itself differentiated (the root's own rule),
    checked against central differences of J and C."""
    W = jnp.asarray(np.random.default_rng(3).normal(size=(6, 10)))

    def objective(tau, force):
        _, _, J, C, _ = DEFAULT.tip_pose_and_jacobians(tau, force, jnp.asarray(M), load="wrench")
        return jnp.sum(W * jnp.concatenate([J, C], axis=1))

    g_tau, g_F = jax.grad(objective, argnums=(0, 1))(jnp.asarray(TAU4), jnp.asarray(F))
    for k in range(4):
        e = np.zeros(4); e[k] = h = 1e-4
        fd = (objective(jnp.asarray(TAU4 + e), jnp.asarray(F)) - objective(jnp.asarray(TAU4 - e), jnp.asarray(F))) / (2 * h)
        np.testing.assert_allclose(g_tau[k], fd, rtol=1e-6, atol=1e-6)
    for k in range(3):
        e = np.zeros(3); e[k] = h = 1e-5
        fd = (objective(jnp.asarray(TAU4), jnp.asarray(F + e)) - objective(jnp.asarray(TAU4), jnp.asarray(F - e))) / (2 * h)
        np.testing.assert_allclose(g_F[k], fd, rtol=1e-6, atol=1e-5)


# ---------------------------------------------------------------------------------------
# The envelope and failures


@pytest.mark.slow
def test_envelope_converges():
    """Random points of the envelope (tensions 0–3 N, |F| ≤ 0.1 N, |M| ≤ 5 mN m)
    and its corners; the full 10,000-point sweep is benchmarks/spatial_envelope.py."""
    rng = np.random.default_rng(0)
    n = 256
    tau = rng.uniform(0, 3, (n, 4))
    d = rng.normal(size=(n, 3)); F_ = 0.1 * d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0, 1, (n, 1)) ** (1 / 3)
    d = rng.normal(size=(n, 3)); M_ = 5e-3 * d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0, 1, (n, 1)) ** (1 / 3)
    # Corners: full tension on one side, the largest load against or across the bend.
    corners = [([3, 0, 0, 0], [-0.1, 0, 0]), ([3, 3, 0, 0], [0, -0.1, 0]), ([3, 0, 0, 0], [0, 0, -0.1]),
               ([3, 0, 0, 0], [0, 0.1, 0]), ([0, 0, 3, 3], [0.0707, 0.0707, 0])]
    tau = np.concatenate([tau, [c[0] for c in corners]])
    F_ = np.concatenate([F_, [c[1] for c in corners]])
    M_ = np.concatenate([M_, np.zeros((len(corners), 3))])
    sol = jax.vmap(lambda t, f, m: DEFAULT.solve(t, f, m))(jnp.asarray(tau), jnp.asarray(F_), jnp.asarray(M_))
    assert bool(jnp.all(sol.result == cf.RESULTS.successful)), int(jnp.sum(sol.result != cf.RESULTS.successful))
    assert bool(jnp.all(jnp.isfinite(sol.position)))
    assert int(jnp.max(sol.num_steps)) <= 8


#: Every trace of `CountingRungeKutta.step` (a Python side effect of tracing).
TRACES = []


class CountingRungeKutta(cf.numerics.AbstractExplicitRungeKutta):
    """The looped Tsit5 step, counting its traces."""

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        TRACES.append(1)
        return cf.LoopedRungeKutta.step(self, terms, t0, t1, y0, args, solver_state, made_jump)


def test_a_solve_that_cannot_converge_reports_it():
    # a solver configuration that no other test compiles: the first call traces
    robot = SpatialTendonRobot(solver=SpatialSolver(ode_solver=CountingRungeKutta(), max_newton_steps=1))
    sol = solve(robot, [3.0, 0, 0, 0], [0, 0.1, 0], np.zeros(3))
    assert sol.result == cf.RESULTS.newton_max_steps_reached
    assert bool(jnp.all(jnp.isnan(sol.position)))
    traced = len(TRACES)
    assert traced > 0
    with pytest.raises(eqx.EquinoxRuntimeError, match="max_newton_steps|Newton"):
        robot.tip_pose(jnp.array([3.0, 0, 0, 0]), jnp.array([0, 0.1, 0]), jnp.zeros(3))
    # the eager throw=True call ran the throw=False program: no trace of its own
    assert len(TRACES) == traced


@pytest.mark.parametrize("kwargs, match", [
    (dict(length=-0.1), "length"),
    (dict(radius=0.0), "radius"),
    (dict(outer_radius=1e-3, inner_radius=2e-3), "inner_radius"),
    (dict(poisson_ratio=0.7), "poisson_ratio"),
    (dict(youngs_modulus=float("nan")), "youngs_modulus"),
    (dict(K_bt=[1.0, -1.0, 1.0]), "K_bt"),
    (dict(tendons=[]), "tendons"),
    (dict(tendons=[Tendon.straight([RHO, 0.0], end=0.5)]), r"tendons\[0\]\.end"),
    (dict(load="torque"), "load"),
    (dict(load="point"), "load_at"),
    (dict(gravity=[0.0, -9.81]), "gravity"),
    (dict(density=-1.0), "density"),
])
def test_bad_parameters_raise_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SpatialTendonRobot(**kwargs)


def test_a_diverging_start_reports_a_non_finite_solve():
    sol = DEFAULT.solve(jnp.asarray(TAU4), jnp.asarray(F), jnp.asarray(M), guess=jnp.full(6, 1e3))
    assert sol.result == cf.RESULTS.nonfinite and bool(jnp.all(jnp.isnan(sol.position)))
    ok = DEFAULT.solve(jnp.asarray(TAU4), jnp.asarray(F), jnp.asarray(M), guess=sol.base_wrench * jnp.nan)
    assert ok.converged  # a NaN guess is "no guess"


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="tensions"):
        DEFAULT.solve(jnp.ones(3), jnp.zeros(3))
    with pytest.raises(ValueError, match="non-negative"):
        DEFAULT.solve(jnp.array([1.0, -0.1, 0, 0]), jnp.zeros(3))
    with pytest.raises(ValueError, match="force"):
        DEFAULT.solve(jnp.ones(4), jnp.zeros(2))
    with pytest.raises(ValueError, match="sample_at"):
        DEFAULT.solve(jnp.ones(4), jnp.zeros(3), sample_at=(0.3,))
    with pytest.raises(ValueError, match="offset"):
        Tendon.straight([0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="end"):
        Tendon.straight([RHO, 0.0], end=-1.0)
    with pytest.raises(ValueError, match="jacobian_steps"):
        SpatialSolver(jacobian_steps=0)
    with pytest.raises(ValueError, match="jacobian_solver"):
        SpatialSolver(jacobian_solver="tsit5")


@pytest.mark.slow
def test_a_coarse_newton_slope_leaves_the_root_unchanged():
    """Newton's slope from one step of another solver (`jacobian_steps`,
    `jacobian_solver`) changes how Newton converges, never where: the same base wrench,
    tip and residual as the exact slope's solve."""
    coarse = SpatialTendonRobot(solver=SpatialSolver(jacobian_steps=1, jacobian_solver=cf.UnrolledRungeKutta()))
    exact = solve(DEFAULT, TAU4, F, M)
    sol = solve(coarse, TAU4, F, M)
    assert bool(sol.converged) and int(sol.num_steps) > int(exact.num_steps)
    np.testing.assert_allclose(sol.position, exact.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.base_wrench, exact.base_wrench, rtol=0, atol=1e-10)
    assert float(jnp.abs(sol.residual).max()) <= 1e-10


@pytest.mark.slow
def test_an_approximate_slope_that_fails_is_retried_by_exact_newton():
    """The chord method on a one-step Tsit5 slope fails at this point of the default
    robot's envelope (at 54 of 200 random points so); `retry_exact` (the default)
    retries it by Newton on the exact slope and finds the default solver's root. In a
    vmapped batch only the lane that failed is retried: the other keeps its chord
    root and count."""
    kw = dict(jacobian_steps=1, jacobian_solver=cf.UnrolledRungeKutta(),
              root_finder=optx.Chord(rtol=1e-10, atol=1e-10))
    plain = SpatialTendonRobot(solver=SpatialSolver(retry_exact=False, **kw))
    chord = SpatialTendonRobot(solver=SpatialSolver(**kw))
    tau = jnp.array([[0.08, 0.37, 2.01, 1.94], TAU4])
    force = jnp.array([[-0.068, -0.032, -0.066], F])
    zero = jnp.zeros(3)
    assert not bool(solve(plain, tau[0], force[0], zero).converged)
    exact = solve(DEFAULT, tau[0], force[0], zero)
    batch = jax.vmap(lambda t, f: chord.solve(t, f, zero))(tau, force)
    assert bool(jnp.all(batch.converged))
    np.testing.assert_allclose(batch.position[0], exact.position, rtol=0, atol=1e-9)
    easy = solve(plain, tau[1], force[1], zero)
    assert bool(easy.converged) and int(batch.num_steps[1]) == int(easy.num_steps)
    np.testing.assert_allclose(batch.position[1], easy.position, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="retry_exact"):
        SpatialSolver(retry_exact=1)


# ---------------------------------------------------------------------------------------
# The shape sensor and a load at an unknown disc (docs/models.md)

SHAPE = SpatialTendonRobot(sensor="shape")
DISC_TAU = jnp.array([1.0, 0.3, 0.2, 0.3])
WEIGHT = 0.005 * 9.81
# Which disc the weight hangs from (cf.selection_monte_carlo over the eight candidate discs)
# is checked by notebooks/04_spatial_force_sensing.ipynb, which the suite executes.


def test_shape_sensor_with_a_point_load_at_every_disc_matches_scipy():
    """The shape sensor's output (the ten discs' positions) for the weight at disc 8 of
    the candidates 3…10 (point loads at every candidate disc, all but one zero: the
    discs' pieces integrated in one scan) against the SciPy reference's positions at
    its cuts; the layout of the output space, and the other sensors' subsets."""
    discs = SHAPE.sensor_at
    assert discs == pytest.approx([L * k / 10 for k in range(1, 11)])
    assert SHAPE.output_space.dim == 30 and SHAPE.measurement_space.coordinate_names[-7:] == (
        "x10", "y10", "z10", "T1", "T2", "T3", "T4")
    candidates = SHAPE.point_load_candidates(direction=[-1.0, 0.0, 0.0])
    assert len(candidates) == 8 and candidates[5].load_dim == 1 and candidates[5].load_at == discs[2:]
    pred = candidates[5].predict(DISC_TAU, jnp.array([WEIGHT]))
    assert pred.ok
    rod = reference_rod(SHAPE)
    P = np.array([-WEIGHT, 0.0, 0.0])
    points = [(s, P if k == 7 else np.zeros(3)) for k, s in enumerate(discs)]
    rod.solve(np.asarray(DISC_TAU), points=points)
    expected = np.concatenate([rod.cut_positions[c] for c in sorted(rod.cut_positions)])
    np.testing.assert_allclose(np.asarray(pred.value), expected, rtol=0, atol=1e-8)
    unloaded = candidates[5].predict(DISC_TAU, jnp.array([0.0]))
    assert np.linalg.norm(np.asarray(pred.value - unloaded.value)[-3:]) > 0.01  # the weight moves the tip 1 cm+
    # subsets: the tip position alone, the orientation alone, positions and orientation
    assert DEFAULT.measuring("tip-pose", orientation=False).output_space.dim == 3
    assert SHAPE.measuring("shape", at=(), orientation=True).output_space.dim == 3
    both = SHAPE.measuring("shape", at=discs[-2:], orientation=True)
    assert both.output_space.dim == 9 and both.output_space.size == 10
    with pytest.raises(ValueError, match="sensor must be one of"):
        SHAPE.measuring("camera")
    with pytest.raises(ValueError, match="must measure some positions"):
        SHAPE.measuring("shape", at=(), orientation=False)
    with pytest.raises(ValueError, match="sensor_at must be an arc length"):
        SHAPE.measuring("shape", at=(0.3,))
    with pytest.raises(ValueError, match="load_direction must be a finite non-zero"):
        SHAPE.estimating("point", 0.1, direction=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not a wrench"):
        SHAPE.estimating("wrench", direction=[1.0, 0.0, 0.0])


# ---------------------------------------------------------------------------------------
# Discs: tension lost to friction at each disc, and the discs' weight


@pytest.mark.slow
def test_friction_at_the_discs_is_a_tendon_ending_at_every_disc():
    """A tendon keeping e^(−μ) of its tension at each disc it passes is, for the rod, a
    bundle of tendons on its routing, one ending at each disc with the tension lost
    there and one at its end with the rest; each disc's weight is a point force at
    it. The friction model (one tendon, per-piece tensions) against that bundle (more
    tendons, each an ordinary ending)."""
    L, discs, mu = 0.242, 3, np.array([0.1, 0.04])
    at = [L * (k + 1) / discs for k in range(discs)]
    tendons = [Tendon.helical(RHO, 0.3, 8.0), Tendon.straight([0.0, RHO])]
    gravity, mass = (0.0, -9.81, 0.0), 2e-3
    robot = SpatialTendonRobot(tendons=tendons, discs=discs, disc_friction=mu, disc_mass=mass, gravity=gravity)
    tau = np.array([1.2, 0.7])
    bundle, tensions = [], []
    for k, t in enumerate(tendons):
        kept = np.exp(-mu[k] * np.arange(discs))  # the tension's share along each piece
        for j, s in enumerate(at):
            share = kept[j] - (kept[j + 1] if j + 1 < discs else 0.0)
            bundle.append(Tendon(t.routing, end=None if j + 1 == discs else s))
            tensions.append(tau[k] * share)
    reference = SpatialTendonRobot(tendons=bundle, gravity=gravity)
    weights = [(s, mass * np.asarray(gravity)) for s in at]
    F = np.array([0.02, -0.01, 0.03])
    sol = robot.solve(tau, F, sample_at=at)
    ref_sol = reference.solve(np.asarray(tensions), F, point_forces=weights, sample_at=at)
    assert bool(sol.converged) and bool(ref_sol.converged)
    np.testing.assert_allclose(np.asarray(sol.positions), np.asarray(ref_sol.positions), rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(sol.rotation), np.asarray(ref_sol.rotation), rtol=0, atol=1e-9)
    # friction changes the shape: the comparison can fail
    plain = SpatialTendonRobot(tendons=tendons, discs=discs, disc_mass=mass, gravity=gravity)
    assert np.abs(np.asarray(plain.solve(tau, F, sample_at=at).position - sol.position)).max() > 1e-3


@pytest.mark.slow
def test_the_tip_derivative_with_respect_to_disc_friction_matches_central_differences():
    tendons = [Tendon.helical(RHO, 0.3, 8.0), Tendon.straight([0.0, RHO])]
    tau, F, mu = np.array([1.2, 0.7]), np.array([0.02, -0.01, 0.03]), np.array([0.1, 0.04])

    def tip(m):
        r = SpatialTendonRobot(tendons=tendons, discs=4, disc_friction=m, disc_mass=2e-3, gravity=(0.0, -9.81, 0.0))
        return r.solve(tau, F).position

    from helpers import central_difference

    np.testing.assert_allclose(jax.jacfwd(tip)(jnp.asarray(mu)), central_difference(tip, mu, 1e-6),
                               rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    (dict(discs=0), "discs"), (dict(discs=[0.1, 0.05]), "discs"), (dict(discs=[0.3]), "discs"),
    (dict(disc_friction=[0.1, 0.2]), "disc_friction"), (dict(disc_mass=-1e-3), "disc_mass"),
])
def test_bad_discs_raise_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SpatialTendonRobot(**kwargs)
