"""The robot model and its shooting solver against independent answers."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import EI, closed_form_two_arc, scipy_tip_pose

import contforce as cf
from contforce.numerics import AbstractExplicitRungeKutta, ShootingParams, ShootingProblem, shoot, shooting_result
from helpers import PAPER_ROBOT as ROBOT, central_difference

MNM = 1e-3  # N m per mN m
MN = 1e-3  # N per mN

TAU_PAPER = jnp.array([12.0, 6.0]) * MNM


def _random_loads(seed, n, tau_max=20 * MNM, f_max=50 * MN):
    rng = np.random.default_rng(seed)
    tau = rng.uniform(-tau_max, tau_max, (n, 2))
    direction = rng.normal(size=(n, 2))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    F = direction * rng.uniform(0, f_max, (n, 1))
    return tau, F


def test_float64_by_default():
    assert ROBOT.tip_pose(TAU_PAPER, jnp.zeros(2)).dtype == jnp.float64


def test_unloaded_matches_closed_form_two_arcs():
    rng = np.random.default_rng(0)
    taus = rng.uniform(-20 * MNM, 20 * MNM, (64, 2))
    taus[:4] = [[0.0, 0.0], [1e-9, -1e-9], [-5 * MNM, 5 * MNM], [20 * MNM, 0.0]]
    poses = jax.vmap(lambda t: ROBOT.tip_pose(t, jnp.zeros(2)))(jnp.asarray(taus))
    expected = np.array([closed_form_two_arc(t) for t in taus])
    np.testing.assert_allclose(np.asarray(poses), expected, rtol=0, atol=1e-9)


def test_loaded_matches_scipy_shooting():
    taus, Fs = _random_loads(1, 12)
    poses = jax.vmap(ROBOT.tip_pose)(jnp.asarray(taus), jnp.asarray(Fs))
    expected = np.array([scipy_tip_pose(t, f) for t, f in zip(taus, Fs)])
    np.testing.assert_allclose(np.asarray(poses), expected, rtol=0, atol=1e-8)


def test_spec_values_at_paper_tau():
    p = np.asarray(ROBOT.tip_pose(TAU_PAPER, jnp.zeros(2)))
    np.testing.assert_allclose(p[:2] * 1e3, [215.324, 98.939], atol=1e-3)
    np.testing.assert_allclose(p[2], 0.687777, atol=1e-6)
    assert float(ROBOT.EI) == pytest.approx(4.222e-3, rel=1e-3)
    J, C = ROBOT.jacobians(TAU_PAPER, jnp.zeros(2))
    sc = np.linalg.svd(np.asarray(C[:2]), compute_uv=False)
    sj = np.linalg.svd(np.asarray(J[:2]), compute_uv=False)
    np.testing.assert_allclose(sc, [1.094, 0.00399], rtol=2e-3)
    np.testing.assert_allclose(sj, [8.58, 0.118], rtol=2e-3)
    assert sc[0] / sc[1] == pytest.approx(275, rel=0.01)


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_jacobians_match_finite_differences(seed):
    taus, Fs = _random_loads(seed, 1)
    tau, F = jnp.asarray(taus[0]), jnp.asarray(Fs[0])
    J, C = ROBOT.jacobians(tau, F)
    J_fd = central_difference(lambda t: ROBOT.tip_pose(t, F), tau, 1e-6)
    C_fd = central_difference(lambda f: ROBOT.tip_pose(tau, f), F, 1e-6)
    np.testing.assert_allclose(np.asarray(J), J_fd, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(C), C_fd, rtol=1e-5, atol=1e-7)


def test_reverse_mode_agrees_with_forward_mode():
    taus, Fs = _random_loads(5, 3)
    for tau, F in zip(jnp.asarray(taus), jnp.asarray(Fs)):
        J, C = ROBOT.jacobians(tau, F)
        for row in range(3):
            g_tau, g_F = jax.grad(lambda t, f: ROBOT.tip_pose(t, f)[row], argnums=(0, 1))(tau, F)
            np.testing.assert_allclose(np.asarray(g_tau), np.asarray(J[row]), rtol=1e-10, atol=1e-14)
            np.testing.assert_allclose(np.asarray(g_F), np.asarray(C[row]), rtol=1e-10, atol=1e-14)


def test_fixed_step_adjoint_against_closed_form_in_both_modes():
    """FixedStepAdjoint on y' = a y over [0, 1]: the value and its derivative in a by
    forward and by reverse mode against exp(a), and the saved trajectory at ts."""
    import diffrax as dfx

    def solve(a, saveat=dfx.SaveAt(t1=True), steps=12, adjoint=cf.FixedStepAdjoint()):
        return dfx.diffeqsolve(
            dfx.ODETerm(lambda t, y, a: a * y), cf.UnrolledRungeKutta(), 0.0, 1.0, 1.0 / steps,
            jnp.array(1.0), args=a, stepsize_controller=dfx.ConstantStepSize(),
            adjoint=adjoint, saveat=saveat, max_steps=steps, throw=False,
        )

    a = jnp.array(-0.7)
    final = lambda a: solve(a).ys[-1]  # noqa: E731
    np.testing.assert_allclose(float(final(a)), np.exp(-0.7), rtol=1e-10)
    np.testing.assert_allclose(float(jax.jacfwd(final)(a)), np.exp(-0.7), rtol=1e-9)
    np.testing.assert_allclose(float(jax.grad(final)(a)), np.exp(-0.7), rtol=1e-9)
    # second derivative, reverse over forward: d²/da² exp(a) = exp(a)
    np.testing.assert_allclose(float(jax.grad(jax.jacfwd(final))(a)), np.exp(-0.7), rtol=1e-8)
    ts = jnp.linspace(0.0, 1.0, 7)
    sol = solve(a, dfx.SaveAt(ts=ts))
    np.testing.assert_allclose(np.asarray(sol.ys), np.exp(-0.7 * np.asarray(ts)), rtol=1e-6)
    # too few steps is reported, never a silently short solve
    cut = dfx.diffeqsolve(
        dfx.ODETerm(lambda t, y, a: a * y), cf.UnrolledRungeKutta(), 0.0, 1.0, 1.0 / 12,
        jnp.array(1.0), args=a, stepsize_controller=dfx.ConstantStepSize(),
        adjoint=cf.FixedStepAdjoint(), max_steps=6, throw=False,
    )
    assert cut.result == dfx.RESULTS.max_steps_reached
    with pytest.raises(ValueError, match="max_steps"):
        dfx.diffeqsolve(
            dfx.ODETerm(lambda t, y, a: a * y), cf.UnrolledRungeKutta(), 0.0, 1.0, 1.0 / 12,
            jnp.array(1.0), args=a, stepsize_controller=dfx.ConstantStepSize(),
            adjoint=cf.FixedStepAdjoint(), max_steps=None,
        )


@pytest.mark.parametrize("adjoint", [pytest.param("direct", marks=pytest.mark.slow), "forward"])
def test_every_adjoint_gives_the_same_jacobians(adjoint):
    """J and C under the default FixedStepAdjoint (one `lax.scan` of the solver's step)
    equal those of `diffrax.diffeqsolve`'s own loops, under ForwardMode and (in the
    slow tier: the same check through another loop) DirectAdjoint."""
    import diffrax as dfx

    other = {"direct": dfx.DirectAdjoint(), "forward": dfx.ForwardMode()}[adjoint]
    taus, Fs = _random_loads(11, 4)
    for tau, F in zip(jnp.asarray(taus), jnp.asarray(Fs)):
        J, C = ROBOT.jacobians(tau, F)
        J_o, C_o = ROBOT.jacobians(tau, F, solver=cf.ShootingSolver(ode_adjoint=other))
        np.testing.assert_allclose(np.asarray(J), np.asarray(J_o), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(np.asarray(C), np.asarray(C_o), rtol=1e-12, atol=1e-14)


def test_compliance_position_block_is_symmetric():
    """Maxwell–Betti reciprocity: ∂x/∂Fy = ∂y/∂Fx for a conservative elastic rod."""
    taus, Fs = _random_loads(6, 8)
    _, Cs = jax.vmap(ROBOT.jacobians)(jnp.asarray(taus), jnp.asarray(Fs))
    Cs = np.asarray(Cs)
    np.testing.assert_allclose(Cs[:, 0, 1], Cs[:, 1, 0], rtol=1e-8, atol=1e-12)
    # and it is not trivially symmetric: the off-diagonal terms are O(1) m/N
    assert np.max(np.abs(Cs[:, 0, 1])) > 1e-2


def test_gradient_with_respect_to_robot_parameters():
    tau, F = TAU_PAPER, jnp.array([20.0, -10.0]) * MN

    def tip_x(E, d, length):
        robot = cf.PlanarTendonRobot(length=length, diameter=d, youngs_modulus=E)
        return robot.tip_pose(tau, F)[0]

    params = np.array([210e9, 0.8e-3, 0.242])
    grads = jax.grad(tip_x, argnums=(0, 1, 2))(*params)
    for i, g in enumerate(grads):
        h = params[i] * 1e-6
        up, down = params.copy(), params.copy()
        up[i] += h
        down[i] -= h
        fd = (tip_x(*up) - tip_x(*down)) / (2 * h)
        np.testing.assert_allclose(float(g), float(fd), rtol=1e-5)
    # filter_grad over the module itself gives the derivative w.r.t. its stored EI
    g_robot = eqx.filter_grad(lambda r: r.tip_pose(tau, F)[0])(ROBOT)
    h = 1e-9
    fd = (
        cf.PlanarTendonRobot(EI=float(ROBOT.EI) + h).tip_pose(tau, F)[0]
        - cf.PlanarTendonRobot(EI=float(ROBOT.EI) - h).tip_pose(tau, F)[0]
    ) / (2 * h)
    np.testing.assert_allclose(float(g_robot.bending_stiffness), float(fd), rtol=1e-5)


@pytest.mark.slow
def test_second_derivatives_through_jacobians():
    """Reverse over forward: grad of a function of C (as the sensor studies need)."""
    F = jnp.array([10.0, 5.0]) * MN

    def log_det(tau):
        _, C = ROBOT.jacobians(tau, F)
        return jnp.linalg.slogdet(C[:2])[1]

    g = jax.grad(log_det)(TAU_PAPER)
    fd = central_difference(log_det, TAU_PAPER, 1e-6)
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-5)


def test_vmap_matches_a_loop():
    taus, Fs = _random_loads(7, 16)
    batched = jax.vmap(ROBOT.tip_pose)(jnp.asarray(taus), jnp.asarray(Fs))
    looped = np.stack([np.asarray(ROBOT.tip_pose(t, f)) for t, f in zip(taus, Fs)])
    np.testing.assert_allclose(np.asarray(batched), looped, rtol=0, atol=1e-14)


#: Every trace of `CountingRungeKutta.step` (a Python side effect: it runs when a
#: program is traced, never when a compiled one runs).
TRACES = []


class CountingRungeKutta(AbstractExplicitRungeKutta):
    """The unrolled Tsit5 step, counting its traces."""

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        TRACES.append(1)
        return cf.UnrolledRungeKutta.step(self, terms, t0, t1, y0, args, solver_state, made_jump)


def test_no_recompilation_across_calls():
    # A solver configuration that no other test compiles, so the first call traces.
    solver = cf.ShootingSolver(ode_solver=CountingRungeKutta(), steps_per_segment=11)
    ROBOT.tip_pose(TAU_PAPER, jnp.zeros(2), solver=solver).block_until_ready()
    first = len(TRACES)
    assert first > 0
    ROBOT.tip_pose(TAU_PAPER * 0.5, jnp.array([0.01, 0.02]), solver=solver).block_until_ready()
    other_robot = cf.PlanarTendonRobot(length=0.2, diameter=1e-3)
    other_robot.tip_pose(TAU_PAPER, jnp.array([-0.01, 0.0]), solver=solver).block_until_ready()
    # an eager throw=True call runs the throw=False program and raises in Python: one
    # program for `tip_pose` (throw=True) and `solve` (throw=False)
    assert bool(ROBOT.solve(TAU_PAPER, jnp.zeros(2), solver=solver).converged)
    assert len(TRACES) == first
    # a different static configuration does trace again (the counter can fail)
    ROBOT.tip_pose(TAU_PAPER, jnp.zeros(2), solver=cf.ShootingSolver(ode_solver=CountingRungeKutta(),
                                                                      steps_per_segment=13))
    assert len(TRACES) > first


def test_warm_start_gives_the_same_root_in_fewer_steps():
    F = jnp.array([30.0, 30.0]) * MN
    cold = ROBOT.solve(TAU_PAPER, F)
    warm = ROBOT.solve(TAU_PAPER, F, u0=cold.u0 + 1e-6)
    assert bool(cold.converged) and bool(warm.converged)
    np.testing.assert_allclose(np.asarray(warm.tip_pose), np.asarray(cold.tip_pose), atol=1e-12)
    assert int(warm.num_steps) < int(cold.num_steps)


def test_backbone_curve_sampling():
    F = jnp.array([30.0, -20.0]) * MN
    sol = ROBOT.solve(TAU_PAPER, F, curve_points=33)
    assert sol.s.shape == (66,) and sol.curve.shape == (66, 4)
    np.testing.assert_allclose(float(sol.s[-1]), 0.242)
    np.testing.assert_allclose(np.asarray(sol.curve[-1, :3]), np.asarray(sol.tip_pose), atol=1e-12)
    np.testing.assert_allclose(np.asarray(sol.curve[0]), [0, 0, 0, float(sol.u0)], atol=1e-15)
    # the curvature jumps by -τ1/EI at L/2
    jump = float(sol.curve[33, 3] - sol.curve[32, 3])
    np.testing.assert_allclose(jump, -12e-3 / EI, rtol=1e-12)
    # and the curve is arc-length parametrised: consecutive chords never exceed ds
    xy = np.asarray(sol.curve[:33, :2])
    ds = np.diff(np.asarray(sol.s[:33]))
    chords = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert np.all(chords <= ds * (1 + 1e-9)) and np.all(chords > 0.99 * ds)


def test_more_tendons_and_a_tip_moment_against_closed_form_arcs():
    terms = [0.05, 0.12, 0.2]
    robot = cf.PlanarTendonRobot(length=0.25, EI=3e-3, tendon_terminations=terms)
    assert robot.has_free_tip_segment and robot.num_tendons == 3
    tau = jnp.array([4.0, -3.0, 7.0]) * MNM
    M = 2.0 * MNM
    p = np.asarray(robot.tip_pose(tau, jnp.zeros(2), moment=M))
    # independent closed form: curvature on each piece is (sum of tendons beyond + M)/EI
    bounds = [0.0, *terms, 0.25]
    bending = [np.sum(np.asarray(tau)[k:]) + M for k in range(3)] + [M]
    x = y = th = 0.0
    for (a, b), m in zip(zip(bounds[:-1], bounds[1:]), bending):
        k = m / 3e-3
        x += (np.sin(th + k * (b - a)) - np.sin(th)) / k
        y += (np.cos(th) - np.cos(th + k * (b - a))) / k
        th += k * (b - a)
    np.testing.assert_allclose(p, [x, y, th], atol=1e-9)


def test_tip_moment_equals_limit_of_a_tip_tendon():
    """A tendon ending at the tip acts as a pure tip moment (loaded case)."""
    one = cf.PlanarTendonRobot(tendon_terminations=[0.121])
    F = jnp.array([20.0, 10.0]) * MN
    p_moment = one.tip_pose(jnp.array([12e-3]), F, moment=6e-3)
    p_paper = ROBOT.tip_pose(TAU_PAPER, F)
    np.testing.assert_allclose(np.asarray(p_moment), np.asarray(p_paper), atol=1e-10)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(length=-0.1), "length"),
        (dict(length=float("nan")), "length"),
        (dict(diameter=0.0), "diameter"),
        (dict(youngs_modulus=-1.0), "youngs_modulus"),
        (dict(EI=0.0), "EI"),
        (dict(EI=float("inf")), "EI"),
        (dict(tendon_terminations=[0.1, 0.3]), "tendon_terminations"),
        (dict(tendon_terminations=[0.0, 0.242]), "tendon_terminations"),
        (dict(tendon_terminations=[0.2, 0.1]), "tendon_terminations"),
        (dict(tendon_terminations=[0.1, float("nan")]), "tendon_terminations"),
        (dict(tendon_terminations=[]), "tendon_terminations"),
    ],
)
def test_invalid_parameters_raise_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        cf.PlanarTendonRobot(**kwargs)


def test_wrong_input_shapes_raise():
    with pytest.raises(ValueError, match="tau must have shape"):
        ROBOT.tip_pose(jnp.zeros(3), jnp.zeros(2))
    with pytest.raises(ValueError, match="F must have shape"):
        ROBOT.tip_pose(TAU_PAPER, jnp.zeros(3))


def test_non_convergence_is_reported_never_silent():
    F = jnp.array([30.0, 30.0]) * MN
    sol = ROBOT.solve(TAU_PAPER, F, solver=cf.ShootingSolver(max_newton_steps=1))
    assert not bool(sol.converged)
    assert sol.result == cf.RESULTS.newton_max_steps_reached
    assert np.all(np.isnan(np.asarray(sol.tip_pose)))
    with pytest.raises(Exception, match="did not converge"):
        ROBOT.tip_pose(TAU_PAPER, F, solver=cf.ShootingSolver(max_newton_steps=1))
    # in a batch, the failed point is flagged and the others are untouched
    taus = jnp.stack([TAU_PAPER, TAU_PAPER])
    Fs = jnp.stack([jnp.zeros(2), jnp.array([jnp.nan, 0.0])])
    batch = jax.vmap(ROBOT.solve)(taus, Fs)
    assert np.asarray(batch.converged).tolist() == [True, False]
    np.testing.assert_allclose(np.asarray(batch.tip_pose[0]), closed_form_two_arc(np.asarray(TAU_PAPER)), atol=1e-9)


def test_past_buckling_is_either_a_true_equilibrium_or_a_reported_failure():
    """A large compressive tip force (far past the ~0.18 N buckling load): whatever
    Newton returns must satisfy the boundary-value problem (checked independently
    with SciPy), or be flagged."""
    for F in ([-3.0, 0.0], [-20.0, 0.5]):
        sol = ROBOT.solve(TAU_PAPER, jnp.array(F))
        if bool(sol.converged):
            from scipy.integrate import solve_ivp

            def rhs(s, y, F=F):
                return [np.cos(y[2]), np.sin(y[2]), y[3], (F[0] * np.sin(y[2]) - F[1] * np.cos(y[2])) / EI]

            y = solve_ivp(rhs, (0, 0.121), [0, 0, 0, float(sol.u0)], rtol=1e-12, atol=1e-14, method="DOP853").y[:, -1]
            y[3] -= 12e-3 / EI
            y = solve_ivp(rhs, (0.121, 0.242), y, rtol=1e-12, atol=1e-14, method="DOP853").y[:, -1]
            assert abs(y[3] - 6e-3 / EI) < 1e-5 * (1 + abs(float(sol.u0)))
            np.testing.assert_allclose(np.asarray(sol.tip_pose), y[:3], atol=1e-6)
        else:
            assert np.all(np.isnan(np.asarray(sol.tip_pose)))


def _cube_root(x, params, config):
    """A shooting problem with a closed-form root: r(x) = x³ − a − b·s (a `fast`, b
    `slow`, s a static scale), outputs x² and a·x; x* = (a + b s)^(1/3)."""
    a, b = params.fast[0], params.slow
    tip = 0.0 if params.tip is None else params.tip
    return (x**3 - a - b * config - tip, (x**2, a * x)), jnp.array(True)


def _cube_problem(config=2.0, **kwargs):
    return ShootingProblem(integrate=_cube_root, config=config, newton_config=config, slope_config=config,
                           root_finder=cf.ShootingSolver().root_finder, max_steps=30, **kwargs)


@pytest.mark.parametrize("with_tip", [False, True])
def test_shooting_core_against_a_closed_form_root(with_tip):
    """`contforce.numerics.shoot`: the root, its status and its implicit-function
    derivatives (fast, slow and tip parameters; first and second order) against the
    closed form x* = (a + 2b + t)^(1/3)."""
    problem = _cube_problem()

    def solve(a, b, t):
        tip = jnp.asarray(t) if with_tip else None  # of the residual's shape
        shot = shoot(problem, ShootingParams(jnp.stack([a]), b, tip), jnp.asarray(1.0))
        return shot.value, shot.outputs, shooting_result(shot.root_result, shot.ok, shot.value)

    a, b, t = 3.0, 0.7, 0.4 if with_tip else 0.0
    x, (x2, ax), result = solve(a, b, t)
    s = a + 2 * b + t
    assert result == cf.RESULTS.successful
    np.testing.assert_allclose([float(x), float(x2), float(ax)], [s ** (1 / 3), s ** (2 / 3), a * s ** (1 / 3)],
                               rtol=1e-12)
    d = s ** (-2 / 3) / 3  # dx*/ds
    grads = jax.grad(lambda a, b, t: solve(a, b, t)[0], argnums=(0, 1, 2))(a, b, t)
    np.testing.assert_allclose(np.asarray(grads), [d, 2 * d, d if with_tip else 0.0], rtol=1e-10)
    # an output's derivative: d(a x*)/da = x* + a dx*/da
    g = jax.jacfwd(lambda a: solve(a, b, t)[1][1])(a)
    np.testing.assert_allclose(float(g), s ** (1 / 3) + a * d, rtol=1e-10)
    # second order, reverse over forward: d²x*/da² = −(2/9) s^(−5/3)
    g2 = jax.grad(jax.jacfwd(lambda a: solve(a, b, t)[0]))(a)
    np.testing.assert_allclose(float(g2), -2 / 9 * s ** (-5 / 3), rtol=1e-8)


def test_shooting_core_reports_no_convergence_and_retries():
    """One Newton step cannot reach the root: `newton_max_steps_reached`, never a
    silent value; a `retry_finder` retries once from the same guess (its steps counted
    with the first attempt's)."""
    params = ShootingParams(jnp.array([3.0]), 0.7)
    one_step = _cube_problem()._replace(max_steps=1)
    shot = shoot(one_step, params, jnp.asarray(1.0))
    assert shooting_result(shot.root_result, shot.ok, shot.value) == cf.RESULTS.newton_max_steps_reached
    assert int(shot.num_steps) == 1
    retried = one_step._replace(retry_finder=cf.ShootingSolver().root_finder)
    shot = shoot(retried, params, jnp.asarray(1.0))
    assert int(shot.num_steps) == 2  # the retry ran, once
    # and with room to converge, the root is the closed form's
    shot = shoot(_cube_problem(), params, jnp.asarray(1.0))
    assert shooting_result(shot.root_result, shot.ok, shot.value) == cf.RESULTS.successful
    np.testing.assert_allclose(float(shot.value), 4.4 ** (1 / 3), rtol=1e-12)
