"""Elastic stability by the conjugate-point test, against closed forms (the clamped
column, cos k(L − s) per bending plane, Euler's load π²EI/4L²) and an independent
discrete model (the Hessian of a link-and-spring elastica's energy)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import contforce as cf
from contforce.apps._config import ConfigError
from contforce.apps._registry import build_model, parse_robot
from contforce.spatial import _solve as spatial_solve

CHECK = cf.ConjugatePointTest()


def _euler(EI, L):
    return np.pi**2 * EI / (4 * L**2)


# --------------------------------------------------------------------------------------
# The planar robot
# --------------------------------------------------------------------------------------


def _discrete_elastica(EI, L, F, phi0, links=400):
    """An independent model: `links` rigid links with rotational springs EI/h, the
    first clamped along +x, a dead tip force F; its equilibrium (from `phi0`) by a
    trust-region minimisation of the energy, and the smallest eigenvalue of the
    energy's Hessian there (negative: unstable)."""
    h = L / links
    F = np.asarray(F)

    def energy(phi):
        d = np.diff(np.concatenate([[0.0], phi]))
        return EI / (2 * h) * d @ d - h * (F[0] * np.cos(phi).sum() + F[1] * np.sin(phi).sum())

    def hessian(phi):
        K = 2 * np.eye(links) - np.eye(links, k=1) - np.eye(links, k=-1)
        K[-1, -1] = 1.0
        return EI / h * K + h * np.diag(F[0] * np.cos(phi) + F[1] * np.sin(phi))

    def gradient(phi):
        d = np.diff(np.concatenate([[0.0], phi]))
        g = EI / h * (d - np.concatenate([d[1:], [0.0]]))
        return g - h * (-F[0] * np.sin(phi) + F[1] * np.cos(phi))

    if not np.any(phi0):  # the straight column is an equilibrium of a purely axial force
        phi = phi0
    else:
        phi = scipy.optimize.minimize(energy, phi0, jac=gradient, hess=hessian, method="trust-exact",
                                      options={"gtol": 1e-12}).x
    assert np.max(np.abs(gradient(phi))) < 1e-9
    return phi, np.linalg.eigvalsh(hessian(phi))[0]


@pytest.fixture(scope="module")
def planar_cases():
    """The checking robot's `stability` at the column's loads and at two branches of
    2 × Euler's load with a slight lateral force (the program the models page's
    example compiles, and one with a warm start)."""
    robot = cf.PlanarTendonRobot(solver=cf.ShootingSolver(stability=CHECK))
    EI, L = float(robot.EI), float(robot.length)
    P = _euler(EI, L)
    factors = [0.5, 0.99, 1.01, 2.0]
    F = [[-f * P, 0.0] for f in factors] + [[-2 * P, 1e-4]] * 2
    tau = jnp.zeros(robot.num_tendons)
    runs = [robot.stability(tau, jnp.asarray(f)) for f in F[:-1]]  # the last near straight
    runs.append(robot.stability(tau, jnp.asarray(F[-1]), u0=16.0))  # buckled along the lateral force
    st = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *runs)
    return robot, P, factors, F, st


def test_planar_column_closed_form(planar_cases):
    """The straight column: det M(s) = cos k(L − s), k² = P/EI, and the test flags the
    equilibrium from 1 % past Euler's load on (the solve's result `unstable`)."""
    robot, P, factors, _, st = planar_cases
    EI, L = float(robot.EI), float(robot.length)
    s = np.asarray(st.s[0])
    assert s[0] == 0.0 and s[-1] == pytest.approx(L)
    for i, f in enumerate(factors):
        k = np.sqrt(f * P / EI)
        np.testing.assert_allclose(np.asarray(st.determinants[i]), np.cos(k * (L - s)), atol=1e-8)
    assert list(np.asarray(st.stable[:4])) == [True, True, False, False]
    assert list(np.asarray(st.result == cf.RESULTS.successful)[:4]) == [True, True, False, False]
    assert list(np.asarray(st.result == cf.RESULTS.unstable)[:4]) == [False, False, True, True]


def test_planar_branches_against_discrete_energy(planar_cases):
    """At twice Euler's load the near-straight equilibrium is unstable and the buckled
    one stable, as the independent discrete model's energy Hessian says of its own."""
    robot, _, _, F, st = planar_cases
    EI, L = float(robot.EI), float(robot.length)
    assert not bool(st.stable[4]) and bool(st.stable[5])
    links = 400
    s = (np.arange(links) + 0.5) * L / links
    for j, phi0 in ((0, np.zeros(links)), (1, 2.0 * np.sin(np.pi * s / (2 * L)))):
        F_j = np.asarray(F[4 + j])
        if j == 0:  # the discrete near-straight equilibrium, by Newton from straight
            phi = np.zeros(links)
            _, lam = _discrete_elastica(EI, L, [F_j[0], 0.0], phi)
            assert lam < 0
        else:
            phi, lam = _discrete_elastica(EI, L, F_j, phi0)
            assert lam > 0 and phi[-1] == pytest.approx(2.17, abs=0.01)  # the elastica's tip angle at 2 P


# --------------------------------------------------------------------------------------
# The spatial robot
# --------------------------------------------------------------------------------------


@eqx.filter_jit
def _column_matrices(robot, force):
    """The test's matrices at the column's exact equilibrium (no tension, a dead axial
    tip force: the base wrench is the force, no moment)."""
    tensions, loads, pieces, _ = spatial_solve._inputs(robot, jnp.zeros(robot.num_actuators), force, jnp.zeros(3),
                                                       (), jnp.full(6, jnp.nan), ())
    x = jnp.concatenate([force, jnp.zeros(3)])
    M, s = spatial_solve.stability_matrices(robot.without_solver(), robot.rod_data(), tensions, loads, pieces, x,
                                            robot.solver, robot.kink_forces)
    return cf.numerics.determinants(M), cf.numerics.is_stable(M), s


@pytest.mark.parametrize("ratio", [1.0, 2.0])
def test_spatial_column_closed_form(ratio):
    """The spatial column, isotropic (`ratio` 1: both bending planes buckle at once, det
    M = cos² ≥ 0, caught by the eigenvalues' half plane) and with a bending stiffness
    twice as large about y (det M = cos k₁(L − s) cos k₂(L − s)); flagged within 1 % of
    the weak plane's Euler load, and with both planes past theirs."""
    tendons = [cf.Tendon.straight([0.008, 0.0])]
    base = cf.SpatialTendonRobot(tendons=tendons)
    EI, GJ = float(base.K_bt[0, 0]), float(base.K_bt[2, 2])
    robot = cf.SpatialTendonRobot(tendons=tendons, K_bt=[EI, ratio * EI, GJ])
    L = float(robot.length)
    P = _euler(EI, L)
    for f, stable in ((0.5, True), (0.99, True), (1.01, False), (2.5 * ratio, False)):
        det, ok, s = _column_matrices(robot, jnp.array([0.0, 0.0, -f * P]))
        s = np.asarray(s)
        k1, k2 = np.sqrt(f * P / EI), np.sqrt(f * P / (ratio * EI))
        np.testing.assert_allclose(np.asarray(det), np.cos(k1 * (L - s)) * np.cos(k2 * (L - s)), atol=1e-7)
        assert bool(ok) == stable, f


@pytest.mark.slow
def test_spatial_solver_reports_unstable():
    """The checking solver: successful below Euler's load, `unstable` (pose NaN) above
    it; at twice Euler's load with a slight lateral force the buckled shape along that
    force is stable and the one against it not (it would turn about the load's axis
    towards the force); the test leaves J and C unchanged."""
    plain = cf.SpatialTendonRobot()
    robot = cf.SpatialTendonRobot(solver=cf.SpatialSolver(stability=CHECK))
    P = _euler(float(robot.K_bt[0, 0]), float(robot.length))
    t = jnp.zeros(4)
    below = robot.solve(t, jnp.array([0.0, 0.0, -0.99 * P]))
    above = robot.solve(t, jnp.array([0.0, 0.0, -1.01 * P]))
    assert below.result == cf.RESULTS.successful and above.result == cf.RESULTS.unstable
    assert np.all(np.isnan(np.asarray(above.position)))
    F = jnp.array([1e-4, 0.0, -2 * P])
    m = 0.0686  # the planar elastica's base moment at 2 P, N m
    along = robot.stability(t, F, guess=jnp.array([1e-4, 0.0, -2 * P, 0.0, m, 0.0]))
    against = robot.stability(t, F, guess=jnp.array([1e-4, 0.0, -2 * P, 0.0, -m, 0.0]))
    assert bool(along.stable) and along.result == cf.RESULTS.successful
    assert not bool(against.stable) and against.result == cf.RESULTS.unstable
    tau, F = jnp.array([1.5, 0.5, 0.2, 0.5]), jnp.array([0.03, 0.02, -0.01])
    a, b = plain.linearize(tau, F), robot.linearize(tau, F)
    np.testing.assert_allclose(np.asarray(b.C), np.asarray(a.C), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(b.J), np.asarray(a.J), rtol=1e-12)


# --------------------------------------------------------------------------------------
# Configuration and bad input
# --------------------------------------------------------------------------------------


def test_check_stability_config_key():
    for model, solver in (("planar", cf.ShootingSolver), ("spatial", cf.SpatialSolver)):
        robot = build_model(parse_robot({"model": model, "check_stability": True}))
        assert isinstance(robot.solver, solver) and isinstance(robot.solver.stability, cf.ConjugatePointTest)
        assert build_model(parse_robot({"model": model})).solver.stability is None
        with pytest.raises(ConfigError, match="check_stability"):
            parse_robot({"model": model, "check_stability": "yes"})
    for solver in (cf.ShootingSolver, cf.SpatialSolver):
        with pytest.raises(ValueError, match="stability must be None or contforce.ConjugatePointTest"):
            solver(stability="conjugate")
