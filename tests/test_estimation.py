"""Uncertainty propagation, the paper's EKF, scenarios and the Monte Carlo."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import contforce as cf
from helpers import DEVICE_BATCH, CountLowerings, PAPER_Q as Q, PAPER_ROBOT as ROBOT, PAPER_TAU as TAU, central_difference

SIGMA_F = np.eye(2) * 1e-4


def _fd_jacobians(tau, F, h=1e-7):
    D = central_difference(lambda x: ROBOT.tip_pose(jnp.asarray(x[:2]), jnp.asarray(x[2:])),
                           np.concatenate([tau, F]), h)
    return D[:, :2], D[:, 2:]


def _numpy_paper_ekf(z, F_prev, Q, Sigma_F):
    """Eqs. 19–20 written out with NumPy, J and C from finite differences."""
    z_tau = z[3:]
    J, C = _fd_jacobians(z_tau, F_prev)
    mu_bar = np.concatenate([np.asarray(ROBOT.tip_pose(jnp.asarray(z_tau), jnp.asarray(F_prev))), z_tau, F_prev])
    Sigma_i = np.zeros((7, 7))
    Sigma_i[:5, :5] = Q
    Sigma_i[5:, 5:] = Sigma_F
    G = np.zeros((7, 7))
    G[:3, 3:5] = J
    G[:3, 5:] = C
    G[3:, 3:] = np.eye(4)
    Sigma_bar = G @ Sigma_i @ G.T
    H = np.hstack([np.eye(5), np.zeros((5, 2))])
    K = Sigma_bar @ H.T @ np.linalg.inv(H @ Sigma_bar @ H.T + Q)
    mu = mu_bar + K @ (z - H @ mu_bar)
    Sigma = (np.eye(7) - K @ H) @ Sigma_bar
    return mu, Sigma


@pytest.mark.parametrize("seed", [0, 1])
def test_paper_ekf_update_matches_numpy_equations(seed):
    rng = np.random.default_rng(seed)
    F_true = rng.uniform(-40e-3, 40e-3, 2)
    F_prev = rng.uniform(-20e-3, 20e-3, 2)
    z = np.concatenate([np.asarray(ROBOT.tip_pose(jnp.asarray(TAU), jnp.asarray(F_true))), TAU])
    z = z + rng.multivariate_normal(np.zeros(5), Q)
    mean, cov = cf.paper_ekf_update(ROBOT, z, F_prev, Q, SIGMA_F)
    mu_ref, Sigma_ref = _numpy_paper_ekf(z, F_prev, Q, SIGMA_F)
    np.testing.assert_allclose(np.asarray(mean), mu_ref, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.asarray(cov), Sigma_ref, rtol=1e-5, atol=1e-12)


def test_paper_ekf_update_rejects_bad_input():
    z = np.zeros(5)
    with pytest.raises(ValueError, match="Q must be positive definite"):
        cf.paper_ekf_update(ROBOT, z, np.zeros(2), -Q, SIGMA_F)
    with pytest.raises(ValueError, match="Sigma_F must be a 2x2"):
        cf.paper_ekf_update(ROBOT, z, np.zeros(2), Q, np.eye(3))
    with pytest.raises(ValueError, match="z must have shape"):
        cf.paper_ekf_update(ROBOT, np.zeros(4), np.zeros(2), Q, SIGMA_F)
    with pytest.raises(ValueError, match="Sigma_F must be symmetric"):
        cf.paper_ekf_update(ROBOT, z, np.zeros(2), Q, np.array([[1e-4, 1e-5], [0.0, 1e-4]]))


def test_a_failed_solve_reports_why_through_the_filters():
    """The solver's status reaches the caller as a RESULTS member, not a boolean: with
    one Newton step allowed (the robot's own solver), the paper's EKF step reports
    Newton running out of steps, and `paper_ekf_update` raises with that message."""
    robot = cf.PlanarTendonRobot(solver=cf.ShootingSolver(max_newton_steps=1))
    F = jnp.array([0.03, 0.03])
    z = jnp.concatenate([ROBOT.tip_pose(jnp.asarray(TAU), F), jnp.asarray(TAU)])
    mean, cov, result = cf.paper_ekf_step(robot, z, F, jnp.asarray(Q), jnp.asarray(SIGMA_F))
    assert result == cf.RESULTS.newton_max_steps_reached
    step = cf.PaperEKF(Q, SIGMA_F).step(robot, F, z)[1]
    assert step.result == cf.RESULTS.newton_max_steps_reached and not bool(step.ok)
    with pytest.raises(Exception, match="did not converge within"):
        cf.paper_ekf_update(robot, z, F, Q, SIGMA_F)
    # the same step with the default solver succeeds
    assert cf.paper_ekf_step(ROBOT, z, F, jnp.asarray(Q), jnp.asarray(SIGMA_F))[2] == cf.RESULTS.successful


def test_pose_uncertainty_propagation_eqs_12_and_14():
    Sigma_tau = np.eye(2) * 1e-6
    mu, cov = cf.pose_from_actuation_uncertainty(ROBOT, TAU, Sigma_tau)
    J, C = _fd_jacobians(TAU, np.zeros(2))
    np.testing.assert_allclose(np.asarray(cov), J @ Sigma_tau @ J.T, rtol=1e-5, atol=1e-14)
    _, cov_F = cf.pose_from_force_uncertainty(ROBOT, TAU, np.zeros(2), SIGMA_F)
    np.testing.assert_allclose(np.asarray(cov_F), C @ SIGMA_F @ C.T, rtol=1e-5, atol=1e-14)
    # the linearisation is good over the region: sample mean/covariance of g agree
    rng = np.random.default_rng(0)
    taus = TAU + rng.multivariate_normal(np.zeros(2), Sigma_tau, 4000)
    P = np.asarray(jax.vmap(lambda t: ROBOT.tip_pose(t, jnp.zeros(2)))(jnp.asarray(taus)))
    np.testing.assert_allclose(np.cov(P[:, :2].T), np.asarray(cov)[:2, :2], rtol=0.08)


def test_ellipse_geometry():
    angle = 0.4
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    cov = R @ np.diag([9.0, 1.0]) @ R.T
    axes, theta, line = cf.ellipse(cov, k=3.0, center=[1.0, 2.0], num_points=64)
    np.testing.assert_allclose(np.asarray(axes), [9.0, 3.0], rtol=1e-12)
    np.testing.assert_allclose(float(theta), angle, atol=1e-12)
    # every polyline point has Mahalanobis distance k from the centre
    d = np.asarray(line) - [1.0, 2.0]
    m = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
    np.testing.assert_allclose(np.sqrt(m), 3.0, rtol=1e-10)


def test_paper_scenarios_follow_spec():
    s1 = cf.paper_test1()
    assert s1.tau.shape == (100, 2) and s1.F.shape == (100, 2)
    np.testing.assert_allclose(np.asarray(s1.tau[0]), TAU)
    np.testing.assert_allclose(np.asarray(s1.tau[-1]), -TAU)
    np.testing.assert_allclose(np.asarray(s1.tau[33]), (1 - 66 / 99) * TAU)
    assert np.all(np.asarray(s1.F[:10]) == 0) and np.allclose(np.asarray(s1.F[10:]), 30e-3)
    s2 = cf.paper_test2()
    np.testing.assert_allclose(np.asarray(s2.F[0]), [2e-3, 2e-3])
    np.testing.assert_allclose(np.asarray(s2.F[48]), [98e-3, 98e-3])
    np.testing.assert_allclose(np.asarray(s2.F[49:]), 100e-3)
    spec = {
        "name": "test1",
        "steps": 100,
        "tau_mNm": [{"kind": "ramp", "from": [12, 6], "to": [-12, -6]}],
        "force_mN": [{"kind": "step", "at": 10, "value": [30, 30]}],
    }
    s = cf.scenario_from_spec(spec)
    np.testing.assert_allclose(np.asarray(s.tau), np.asarray(s1.tau), atol=1e-15)
    np.testing.assert_allclose(np.asarray(s.F), np.asarray(s1.F))
    with pytest.raises(ValueError, match=r"scenario.force_mN\[0\].kind"):
        cf.scenario_from_spec({"steps": 5, "force_mN": [{"kind": "jump"}]})
    with pytest.raises(ValueError, match="unknown key"):
        cf.scenario_from_spec({"steps": 5, "forces": []})
    with pytest.raises(ValueError, match="'tau' is now .*tau_mNm"):  # a key says its unit
        cf.scenario_from_spec({"steps": 5, "tau": []})
    # the spatial robot's tensions, in N: the unit is the key's
    tension = cf.scenario_from_spec({"steps": 3, "tension_N": [{"kind": "hold", "value": [1.0, 0.5]}]},
                                    actuation="tension_N", load_dim=3)
    np.testing.assert_array_equal(np.asarray(tension.tau), [[1.0, 0.5]] * 3)


def _short_scenario():
    return cf.scenario_from_spec(
        {"steps": 12, "tau_mNm": [{"kind": "hold", "value": [12, 6]}],
         "force_mN": [{"kind": "step", "at": 2, "value": [20, 10]}]}
    )


@pytest.mark.xdist_group("short-monte-carlo")
def test_monte_carlo_is_reproducible_across_batch_sizes():
    filt = cf.PaperEKF(Q, SIGMA_F)
    runs = [
        cf.monte_carlo(ROBOT, _short_scenario(), filt, Q, num_trials=n, seed=3, batch_size=b,
                       device_batch=DEVICE_BATCH)
        for n, b in ((64, 1), (64, 7), (64, 64), (70, 13))
    ]
    # Trial i's noise depends only on (seed, i), and every compiled call has the same
    # width, so the numbers are bitwise identical whatever the batch size or count.
    for other in runs[1:]:
        np.testing.assert_array_equal(other.F_est[:64], runs[0].F_est)
        np.testing.assert_array_equal(other.F_cov[:64], runs[0].F_cov)
    different = cf.monte_carlo(ROBOT, _short_scenario(), filt, Q, num_trials=64, seed=4,
                               device_batch=DEVICE_BATCH)
    assert np.max(np.abs(different.F_est - runs[0].F_est)) > 1e-4


def test_failed_solves_are_masked_and_counted():
    filt = cf.RecursiveEKF(Q, np.eye(2) * 1e-7, np.eye(2) * 1e-6)
    zs = jnp.asarray(np.tile(np.concatenate([np.asarray(ROBOT.tip_pose(jnp.asarray(TAU), jnp.zeros(2))), TAU]), (6, 1)))
    zs = zs.at[3, 0].set(jnp.nan)
    steps = cf.run_filter(filt, ROBOT, zs)
    ok = np.asarray(steps.ok)
    assert ok.tolist() == [True, True, True, False, True, True]
    assert np.all(np.isfinite(np.asarray(steps.F_mean)))
    np.testing.assert_array_equal(np.asarray(steps.F_mean[3]), np.asarray(steps.F_mean[2]))
    metrics = cf.summarize(
        np.asarray(steps.F_mean)[None], np.asarray(steps.F_cov)[None], ok[None]
    )
    assert metrics["solver_failures"] == 1 and np.isfinite(metrics["final_rmse"])


@pytest.mark.xdist_group("paper")
def test_paper_test2_needs_the_better_sensor():
    """Paper §IV: test 2 (force along the stiff direction) converges poorly with Q and
    converges with the 100-average sensor and Q/100."""
    s2 = cf.paper_test2()
    kw = dict(num_trials=48, seed=0, device_batch=DEVICE_BATCH)
    poor = cf.monte_carlo(ROBOT, s2, cf.PaperEKF(Q, SIGMA_F), Q, **kw)
    good = cf.monte_carlo(ROBOT, s2, cf.PaperEKF(Q / 100, SIGMA_F), Q, num_average=100, **kw)
    assert good.metrics["final_rmse"] * 4 < poor.metrics["final_rmse"]
    assert good.metrics["final_rmse"] < 15e-3
    assert poor.metrics["solver_failures"] == 0 and good.metrics["solver_failures"] == 0


@pytest.mark.xdist_group("paper")
def test_paper_test1_error_falls_and_the_better_sensor_gives_smaller_flatter_ellipses():
    """Paper §IV, test 1: the force error falls over the run; with the 10-average
    sensor and Q/10 the reported force ellipses are smaller and flatter."""
    s1 = cf.paper_test1()
    kw = dict(num_trials=48, seed=0, device_batch=DEVICE_BATCH)
    base = cf.monte_carlo(ROBOT, s1, cf.PaperEKF(Q, SIGMA_F), Q, **kw)
    better = cf.monte_carlo(ROBOT, s1, cf.PaperEKF(Q / 10, SIGMA_F), Q, num_average=10, **kw)
    rmse = base.metrics["rmse"]
    assert rmse[-10:].mean() < 0.5 * rmse[10:15].mean()  # the jump is forgotten

    def axes(res):
        ev = np.linalg.eigvalsh(res.F_cov[:, 20:].reshape(-1, 2, 2))
        return np.sqrt(ev).mean(axis=0)  # (minor, major), mean over trials and steps

    minor_q, major_q = axes(base)
    minor_b, major_b = axes(better)
    assert major_b * minor_b < 0.5 * major_q * minor_q  # smaller (area)
    assert major_b / minor_b > 1.5 * major_q / minor_q  # flatter


# ---------------------------------------------------------------------------------------
# The static-load MAP, its evidence, model comparison


def _linear(seed, k=3, n=2, d=2):
    r = np.random.default_rng(seed)
    return cf.LinearForceModel(jnp.asarray(r.normal(size=k)), jnp.asarray(r.normal(size=(k, n))),
                               jnp.asarray(r.normal(size=(k, d))))


def _gaussian_evidence(model, zs, Q, P0, F0, s):
    """log p(z_1..N) of the linear model with τ ~ N(0, s² I) (a dense Gaussian over all
    the stacked measurements), plus log(2π s²)^(n/2): the flat-prior limit as s grows."""
    J, C, p0 = (np.asarray(a) for a in (model.J, model.C, model.p0))
    n, d = J.shape[1], C.shape[1]
    N = zs.shape[0]
    H = np.tile(np.block([[J, C], [np.eye(n), np.zeros((n, d))]]), (N, 1))
    mean = np.tile(np.concatenate([p0 + C @ F0, np.zeros(n)]), N)
    P = scipy_block_diag(s**2 * np.eye(n), P0)
    S = H @ P @ H.T + np.kron(np.eye(N), Q)
    r = zs.reshape(-1) - mean
    _, logdet = np.linalg.slogdet(S)
    return -0.5 * (r @ np.linalg.solve(S, r) + logdet + r.size * np.log(2 * np.pi)) + 0.5 * n * np.log(2 * np.pi * s**2)


def scipy_block_diag(*blocks):
    import scipy.linalg

    return scipy.linalg.block_diag(*blocks)


def test_static_load_evidence_is_the_linear_gaussian_marginal_likelihood():
    """For a linear model the Laplace evidence is exact: it equals the dense Gaussian
    marginal likelihood of all N measurements (the flat τ prior as the limit of a broad
    one), and the MAP and its covariance are the Gaussian posterior's; the model
    comparison's posterior follows from the two evidences."""
    rng = np.random.default_rng(0)
    m1, m2 = _linear(1), _linear(2)
    Q = np.diag(rng.uniform(0.5, 1.5, 5)) * 0.01
    P0, F0 = np.diag([0.3, 0.5]), np.array([0.1, -0.2])
    tau, F = np.array([0.3, -0.4]), np.array([0.2, 0.1])
    h = np.concatenate([np.asarray(m1.p0) + np.asarray(m1.J) @ tau + np.asarray(m1.C) @ F, tau])
    zs = h + rng.multivariate_normal(np.zeros(5), Q, size=6)
    logs = []
    for m in (m1, m2):
        est = cf.static_load_map(m, zs, Q, P_F0=P0, F0=F0)
        assert est.ok
        # Richardson extrapolation of the broad prior's O(1/s²) error to s → ∞
        # (s = 10 and 100: a broader prior loses digits to the dense covariance's condition)
        e1, e2 = (_gaussian_evidence(m, zs, Q, P0, F0, s) for s in (1e1, 1e2))
        exact = e2 + (e2 - e1) / 99
        assert float(est.log_evidence) == pytest.approx(exact, abs=1e-6)
        logs.append(exact)
    # the Gaussian posterior of F (τ's prior flat): information form
    J, C = np.asarray(m1.J), np.asarray(m1.C)
    A = np.block([[J, C], [np.eye(2), np.zeros((2, 2))]])
    info = 6 * A.T @ np.linalg.solve(Q, A) + scipy_block_diag(np.zeros((2, 2)), np.linalg.inv(P0))
    r = (zs - np.concatenate([np.asarray(m1.p0), np.zeros(2)])).sum(axis=0)
    x = np.linalg.solve(info, A.T @ np.linalg.solve(Q, r) + np.r_[0, 0, np.linalg.solve(P0, F0)])
    est = cf.static_load_map(m1, zs, Q, P_F0=P0, F0=F0)
    sigma = np.sqrt(np.diag(np.linalg.inv(info)))
    assert np.all(np.abs(np.r_[est.actuation, est.F] - x) < 1e-4 * sigma)  # the stopping tolerance
    np.testing.assert_allclose(est.F_cov, np.linalg.inv(info)[2:, 2:], rtol=1e-9)
    cmp = cf.compare_models([m1, m2], zs, Q, P_F0=P0, F0=F0, prior=[0.25, 0.75])
    logit = np.array(logs) + np.log([0.25, 0.75])
    np.testing.assert_allclose(cmp.posterior, np.exp(logit - np.logaddexp(*logit)), atol=1e-9)
    assert int(cmp.best) == 0


def test_static_load_map_on_the_robot_matches_scipy_least_squares():
    """On the planar robot (nonlinear), the Gauss–Newton MAP of a static load from five
    measurements equals SciPy's least_squares on the same whitened residuals."""
    from scipy.optimize import least_squares

    robot = cf.PlanarTendonRobot()
    tau, F = jnp.array([12e-3, 6e-3]), jnp.array([0.03, 0.02])
    sig = np.array([1e-3, 1e-3, np.radians(1.0), 1e-3, 1e-3])
    Q = np.diag(sig**2)
    z = np.concatenate([np.asarray(robot.tip_pose(tau, F)), np.asarray(tau)])
    zs = z + np.random.default_rng(1).normal(size=(5, 5)) * sig
    est = cf.static_load_map(robot, zs, Q, P_F0=0.2**2)
    assert est.ok
    pose = jax.jit(lambda t, f: robot.tip_pose(t, f))

    def whitened(x):
        h = np.concatenate([np.asarray(pose(jnp.asarray(x[:2]), jnp.asarray(x[2:]))), x[:2]])
        return np.concatenate([((zs - h) / sig).ravel(), x[2:] / 0.2])

    ref = least_squares(whitened, np.r_[zs[:, 3:].mean(axis=0), 0.0, 0.0], method="lm", x_scale=[1e-3, 1e-3, 1e-2, 1e-2],
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    x = np.r_[est.actuation, est.F]
    # at least as low a cost as SciPy's optimum, and the same point to 1e-4 of the posterior σ
    assert np.sum(whitened(x) ** 2) <= np.sum(whitened(ref.x) ** 2) + 1e-10
    sigma = np.sqrt(np.r_[np.diag(est.actuation_cov), np.diag(est.F_cov)])
    assert np.all(np.abs(x - ref.x) < 1e-4 * sigma), (x - ref.x) / sigma
    assert float(est.chi2) == pytest.approx(np.sum(whitened(x)[:-2] ** 2), rel=1e-10)


def test_static_load_map_rejects_bad_input():
    m = _linear(1)
    Q = np.eye(5) * 0.01
    with pytest.raises(ValueError, match=r"zs must have shape \(N, 5\)"):
        cf.static_load_map(m, np.zeros((3, 4)), Q)
    with pytest.raises(ValueError, match="Q must be positive definite"):
        cf.static_load_map(m, np.zeros((3, 5)), -Q)
    with pytest.raises(ValueError, match="measures something else"):
        cf.compare_models([m, _linear(2, k=4)], np.zeros((3, 5)), Q)
    with pytest.raises(ValueError, match="prior must be K = 2"):
        cf.compare_models([m, _linear(2)], np.zeros((3, 5)), Q, prior=[1.0, -1.0])


@pytest.mark.xdist_group("short-monte-carlo")
def test_repeated_calls_reuse_one_compiled_program():
    """Compile once: a second call with the same structure (other values, another trial
    count up to the compiled width, another static_from) lowers no program at all."""
    filt = cf.PaperEKF(Q, SIGMA_F)
    # the default width (8) is the batch-size test's program (same group: compiled once)
    first = cf.monte_carlo(ROBOT, _short_scenario(), filt, Q, num_trials=4, seed=1)
    with CountLowerings() as c:
        again = cf.monte_carlo(ROBOT, _short_scenario(), cf.PaperEKF(Q * 2, SIGMA_F), Q, num_trials=8, seed=1)
    assert c.count == 0
    assert again.F_est.shape[0] == 8 and np.all(np.isfinite(again.F_est))
    assert np.max(np.abs(again.F_est[:4] - first.F_est)) > 0  # another filter covariance: other numbers
    with CountLowerings() as c:
        cf.scenario_force_crlb(ROBOT, _short_scenario(), Q, 2)
    with CountLowerings() as c2:
        bound = cf.scenario_force_crlb(ROBOT, _short_scenario(), Q * 4, 5)
    assert c.count > 0 and c2.count == 0
    taus = np.asarray(_short_scenario().tau)[5:]
    np.testing.assert_allclose(bound, cf.trajectory_force_crlb(ROBOT, taus, _short_scenario().F[-1], Q * 4), rtol=1e-12)
    with pytest.raises(ValueError, match="static_from"):
        cf.scenario_force_crlb(ROBOT, _short_scenario(), Q, 12)

    models = [_linear(0), _linear(0)]
    models[1] = cf.LinearForceModel(models[0].p0 + 0.1, models[0].J, models[0].C)
    r = np.random.default_rng(3)
    zs = jnp.asarray(r.normal(size=(6, 5)))
    Qm = jnp.eye(5) * 0.1
    cf.static_load_map(models[0], zs, Qm)
    cf.compare_models(models, zs, Qm)
    zs2, Qm2 = zs + 1.0, Qm * 2
    with CountLowerings() as c:
        est = cf.static_load_map(models[1], zs2, Qm2)
        comparison = cf.compare_models(models, zs2, Qm)
    assert c.count == 0
    assert bool(est.ok) and np.isclose(float(np.sum(comparison.posterior)), 1.0)
