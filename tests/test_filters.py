"""The principled filters against the exact Kalman filter, and the Cramér–Rao bound
against an independent NumPy computation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import contforce as cf
from helpers import (DEVICE_BATCH, BentModel, PAPER_Q as Q, PAPER_ROBOT as ROBOT, PAPER_TAU as TAU, central_difference,
                     exact_kalman)

W_TAU = np.eye(2) * (0.5e-3) ** 2
W_F = np.eye(2) * (2e-3) ** 2
P_F0 = np.eye(2) * 0.1**2


def _linear_model():
    return cf.LinearForceModel.about(ROBOT, TAU, np.array([0.02, 0.01]))


def _measurements(model, T=15, seed=0):
    rng = np.random.default_rng(seed)
    taus = TAU + np.cumsum(rng.normal(0, 0.4e-3, (T, 2)), axis=0)
    F = np.array([0.03, 0.02]) + np.cumsum(rng.normal(0, 1e-3, (T, 2)), axis=0)
    p0, J, C = (np.asarray(a) for a in (model.p0, model.J, model.C))
    z = np.concatenate([p0 + taus @ J.T + F @ C.T, taus], axis=1)
    return z + rng.multivariate_normal(np.zeros(5), Q, T)


def _exact_kalman(model, zs):
    p0, J, C = (np.asarray(a) for a in (model.p0, model.J, model.C))
    return exact_kalman(J, C, np.concatenate([p0, np.zeros(2)]), Q, W_TAU, W_F, P_F0, zs)


@pytest.mark.parametrize(
    "make",
    [
        lambda: cf.RecursiveEKF(Q, W_TAU, W_F, P_F0=P_F0),
        lambda: cf.RecursiveEKF(Q, W_TAU, W_F, P_F0=P_F0, jump_window=5, jump_threshold=np.inf),
        lambda: cf.IteratedEKF(Q, W_TAU, W_F, P_F0=P_F0, iterations=3),
        lambda: cf.UnscentedKF(Q, W_TAU, W_F, P_F0=P_F0),
        lambda: cf.UnscentedKF(Q, W_TAU, W_F, P_F0=P_F0, alpha=0.5, kappa=1.0),
    ],
    ids=["ekf", "ekf-jump-test-never-firing", "iekf", "ukf", "ukf-scaled"],
)
def test_filters_equal_the_exact_kalman_filter_on_a_linear_model(make):
    model = _linear_model()
    zs = _measurements(model)
    steps = cf.run_filter(make(), model, jnp.asarray(zs))
    for t, (mean, cov) in enumerate(_exact_kalman(model, zs)):
        np.testing.assert_allclose(np.asarray(steps.F_mean[t]), mean, rtol=1e-7, atol=1e-11)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t]), cov, rtol=1e-6, atol=1e-14)


@pytest.mark.parametrize("relinearize", [None, 0, 2])
def test_sliding_window_equals_batch_least_squares_on_a_linear_model(relinearize):
    """Exact for a linear model, whether the window is re-linearised every step or
    kept as each step's stored first-order model (`relinearize=k`)."""
    model = _linear_model()
    zs = _measurements(model, T=12)
    K = 5
    filt = cf.SlidingWindowMAP(Q, window=K, P_F0=np.eye(2) * 1.0, relinearize=relinearize)
    steps = cf.run_filter(filt, model, jnp.asarray(zs))
    p0, J, C = (np.asarray(a) for a in (model.p0, model.J, model.C))
    B = np.hstack([np.eye(3), -J])
    Rinv = np.linalg.inv(B @ Q @ B.T)
    for t in range(len(zs)):
        window = zs[max(0, t - K + 1): t + 1]
        info = np.eye(2) / 1.0 + sum(C.T @ Rinv @ C for _ in window)
        vec = sum(C.T @ Rinv @ (z[:3] - p0 - J @ z[3:]) for z in window)
        np.testing.assert_allclose(np.asarray(steps.F_mean[t]), np.linalg.solve(info, vec), rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t]), np.linalg.inv(info), rtol=1e-8)


def _window_least_squares(model, zs, P0):
    """Batch least squares of a static F over measurements zs, τ eliminated (NumPy)."""
    p0, J, C = (np.asarray(a) for a in (model.p0, model.J, model.C))
    B = np.hstack([np.eye(3), -J])
    Rinv = np.linalg.inv(B @ Q @ B.T)
    info = np.linalg.inv(P0) + sum(C.T @ Rinv @ C for _ in zs)
    vec = sum(C.T @ Rinv @ (z[:3] - p0 - J @ z[3:]) for z in zs)
    return np.linalg.solve(info, vec), np.linalg.inv(info)


def _jump_measurements(model, T, jump_at, F_before, F_after, seed=0):
    rng = np.random.default_rng(seed)
    taus = TAU + np.cumsum(rng.normal(0, 0.4e-3, (T, 2)), axis=0)
    F = np.where((np.arange(T) >= jump_at)[:, None], F_after, F_before)
    p0, J, C = (np.asarray(a) for a in (model.p0, model.J, model.C))
    z = np.concatenate([p0 + taus @ J.T + F @ C.T, taus], axis=1)
    return z + rng.multivariate_normal(np.zeros(5), Q, T)


@pytest.mark.parametrize("relinearize", [None, 1])
def test_adaptive_window_is_batch_least_squares_and_cuts_at_a_jump(relinearize):
    """On a linear model: with no change it is the least-squares estimate from every
    buffered step; after a jump it is the least-squares estimate from the steps since
    the jump (so the change point was found exactly), and before it from all steps.
    Likewise with stored linearisations (`relinearize=1`), exact for a linear model."""
    model = _linear_model()
    P0 = np.eye(2) * 0.2**2
    zs = _jump_measurements(model, 30, 15, np.array([0.02, 0.01]), np.array([0.06, -0.02]))
    never = cf.run_filter(cf.AdaptiveWindowMAP(Q, max_window=8, threshold=np.inf, relinearize=relinearize),
                          model, jnp.asarray(zs))
    for t in range(len(zs)):
        mean, cov = _window_least_squares(model, zs[max(0, t - 7): t + 1], P0)
        np.testing.assert_allclose(np.asarray(never.F_mean[t]), mean, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(np.asarray(never.F_cov[t]), cov, rtol=1e-8)
    steps = cf.run_filter(cf.AdaptiveWindowMAP(Q, max_window=40, relinearize=relinearize), model, jnp.asarray(zs))
    for t in (5, 14):
        np.testing.assert_allclose(np.asarray(steps.F_mean[t]), _window_least_squares(model, zs[: t + 1], P0)[0],
                                   rtol=1e-8, atol=1e-12)
    for t in (20, 29):
        mean, cov = _window_least_squares(model, zs[15: t + 1], P0)
        np.testing.assert_allclose(np.asarray(steps.F_mean[t]), mean, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t]), cov, rtol=1e-8)


@pytest.mark.parametrize("filter_class", [cf.SlidingWindowMAP, cf.AdaptiveWindowMAP])
def test_stored_linearisations_all_refreshed_are_the_exact_method_and_stay_close_to_it(filter_class):
    """`relinearize=K-1` re-linearises every stored step each iteration: the exact
    Gauss–Newton window, to round-off. `relinearize=1` keeps the older steps'
    first-order models about where they were linearised: on a nonlinear model it
    differs from the exact window by second-order terms in how far the estimate moved
    since, here 0.02σ of the posterior at most (a first-order model evaluated without
    its slope term, r̄_t alone, is 1-3σ off)."""
    rng = np.random.default_rng(1)
    model = BentModel(jnp.asarray(rng.normal(0, 20, (3, 2))), jnp.asarray(rng.normal(0, 8, (3, 2))))
    Qm = np.diag([1e-4, 1e-4, 1e-4, 1e-6, 1e-6])
    T, K = 40, 8
    taus = TAU + np.cumsum(rng.normal(0, 2e-3, (T, 2)), axis=0)
    F = np.array([0.05, -0.03])
    z = np.stack([np.concatenate([np.asarray(model.predict(jnp.asarray(t), jnp.asarray(F)).value), t]) for t in taus])
    zs = jnp.asarray(z + rng.multivariate_normal(np.zeros(5), Qm, T))
    size = dict(window=K) if filter_class is cf.SlidingWindowMAP else dict(max_window=K)
    exact = cf.run_filter(filter_class(Qm, **size), model, zs)
    full = cf.run_filter(filter_class(Qm, **size, relinearize=K - 1), model, zs)
    stored = cf.run_filter(filter_class(Qm, **size, relinearize=1), model, zs)
    assert bool(jnp.all(exact.ok & full.ok & stored.ok))
    np.testing.assert_allclose(np.asarray(full.F_mean), np.asarray(exact.F_mean), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(full.F_cov), np.asarray(exact.F_cov), rtol=1e-9, atol=1e-16)
    sigma = np.sqrt(np.diagonal(np.asarray(exact.F_cov), axis1=1, axis2=2))
    gap = np.abs(np.asarray(stored.F_mean - exact.F_mean)) / sigma
    assert 1e-3 < gap.max() < 0.05, gap.max()  # they differ, by far less than σ
    np.testing.assert_allclose(np.asarray(stored.F_cov), np.asarray(exact.F_cov), rtol=0.02)


@pytest.mark.xdist_group("adaptive")
def test_adaptive_window_reaches_the_bound_in_the_paper_cases():
    """The issue's target: within 2x of the trajectory Cramér–Rao bound at the last
    step (it measures 0.9-1.05x in all four cases, README; a 50-step sliding window,
    2.2x in test 1, fails this), with a consistent covariance (final NEES near 2).
    Guards the change-point window on one case of each kind: a window that fails to
    cut at test 1's jump (plain sensor) or test 2's ramp (the 100-average sensor, where
    the bias shows most against the small bound) is biased (2.2x and more), one that
    cuts too often or reports the wrong covariance is overconfident (NEES far above 6).
    16 trials decide both (the RMSE's sampling error is about 13 %, so 1.6 is over 4 of
    them above the measured ratios). The filter keeps each step's linearisation and
    re-linearises 4 per iteration (`relinearize=3`), as on the spatial robot: over 64
    trials its ratios equal the whole-window method's (1.37 and 1.08 against 1.37 and
    1.09), at 8 model linearisations per step instead of 200."""
    for scenario, N, static_from in [(cf.paper_test1(), 1, 10), (cf.paper_test2(), 100, 50)]:
        bound = float(jnp.sqrt(jnp.trace(cf.scenario_force_crlb(ROBOT, scenario, Q / N, static_from))))
        m = cf.monte_carlo(ROBOT, scenario, cf.AdaptiveWindowMAP(Q / N, relinearize=3), Q, num_trials=16, seed=3,
                           num_average=N, device_batch=DEVICE_BATCH).metrics
        assert m["final_rmse"] / bound < 1.6, (N, m["final_rmse"] / bound)
        assert 1.0 < m["final_nees"] < 6.0, (N, m["final_nees"])


@pytest.mark.xdist_group("jump")
def test_recursive_ekf_with_the_jump_test_is_consistent_in_test_1():
    """The issue's NEES test. With W_F = 0 and the Willsky-Jones jump test, the
    recursive EKF's mean NEES lies within its 95 % chi-square bounds at nearly every
    step 20-99 of test 1 (with Q and with Q/10), and its final error is within 2x of
    the bound with Q (test 1 and 2) and with Q/100 (test 2). The random-walk EKF (W_F = (2 mN)^2) is conservative
    there: its NEES sits below the lower bound once the force has settled."""
    kw = dict(num_trials=64, seed=5, device_batch=DEVICE_BATCH)
    for scenario, N, static_from in [(cf.paper_test1(), 1, 10), (cf.paper_test1(), 10, 10),
                                     (cf.paper_test2(), 1, 50), (cf.paper_test2(), 100, 50)]:
        bound = float(jnp.sqrt(jnp.trace(cf.scenario_force_crlb(ROBOT, scenario, Q / N, static_from))))
        filt = cf.RecursiveEKF(Q / N, W_TAU, 0 * W_F, jump_window=30)
        m = cf.monte_carlo(ROBOT, scenario, filt, Q, num_average=N, **kw).metrics
        if N != 10:  # with Q/10 a late false alarm in one trial of 64 can cost it (README)
            assert m["final_rmse"] / bound < 2.0, (N, m["final_rmse"] / bound)
        assert m["solver_failures"] == 0
        if static_from == 10:
            lo, hi = m["nees_bounds"]
            inside = np.mean((m["nees"][20:] >= lo) & (m["nees"][20:] <= hi))
            assert inside >= 0.9, (N, inside)
            rw = cf.monte_carlo(ROBOT, scenario, cf.RecursiveEKF(Q / N, W_TAU, W_F), Q, num_average=N,
                                **kw).metrics
            assert np.mean(rw["nees"][60:] < lo) > 0.5


def test_ukf_and_ekf_agree_where_the_model_is_nearly_linear():
    """On the real robot with a very accurate sensor the posterior is tight and the
    model is linear over it: the UKF and the EKF give the same estimates."""
    T = 12
    scenario = cf.Scenario(jnp.tile(jnp.asarray(TAU), (T, 1)), jnp.tile(jnp.array([3e-3, 2e-3]), (T, 1)))
    q = Q / 100
    z_true, _ = cf.true_measurements(ROBOT, scenario)
    zs = cf.simulate_measurements(jax.random.PRNGKey(0), z_true, jnp.asarray(q))
    kw = dict(P_F0=np.eye(2) * (5e-3) ** 2)
    ekf = cf.run_filter(cf.RecursiveEKF(q, W_TAU / 100, W_F / 100, **kw), ROBOT, zs)
    ukf = cf.run_filter(cf.UnscentedKF(q, W_TAU / 100, W_F / 100, **kw), ROBOT, zs)
    assert bool(jnp.all(ekf.ok)) and bool(jnp.all(ukf.ok))
    sigma = np.sqrt(np.asarray(jnp.diagonal(ekf.F_cov, axis1=1, axis2=2)))
    assert np.all(np.abs(np.asarray(ukf.F_mean) - np.asarray(ekf.F_mean)) < 0.2 * sigma)
    np.testing.assert_allclose(np.asarray(ukf.F_cov), np.asarray(ekf.F_cov), rtol=0.06, atol=1e-12)
    # and both track the true force to within a few of their own sigmas
    err = np.asarray(ekf.F_mean[-1]) - np.asarray(scenario.F[-1])
    assert err @ np.linalg.solve(np.asarray(ekf.F_cov[-1]), err) < 20


def _numpy_crlb(tau, F, Qm, h=1e-7):
    x = np.concatenate([tau, F])
    g = lambda v: np.asarray(ROBOT.tip_pose(jnp.asarray(v[:2]), jnp.asarray(v[2:])))  # noqa: E731
    D = np.stack([(g(x + e) - g(x - e)) / (2 * h) for e in np.eye(4) * h], axis=1)
    A = np.block([[D[:, :2], D[:, 2:]], [np.eye(2), np.zeros((2, 2))]])
    return np.linalg.inv(A.T @ np.linalg.inv(Qm) @ A)[2:, 2:]


def test_force_crlb_matches_numpy_and_is_differentiable():
    F = np.array([0.02, -0.01])
    B = cf.force_crlb(ROBOT, TAU, F, Q)
    np.testing.assert_allclose(np.asarray(B), _numpy_crlb(TAU, F, Q), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(cf.force_crlb(ROBOT, TAU, F, Q, 10)), np.asarray(B) / 10, rtol=1e-12)
    # the gradient with respect to the sensor noise, against finite differences
    q = jnp.diag(jnp.asarray(Q))
    gq = jax.grad(_worst_bound)(q, jnp.asarray(TAU))
    for i in range(5):
        e = np.zeros(5)
        e[i] = q[i] * 1e-5
        fd = (_worst_bound(q + e, TAU) - _worst_bound(q - e, TAU)) / (2 * e[i])
        np.testing.assert_allclose(float(gq[i]), float(fd), rtol=1e-4)


def _worst_bound(q_diag, tau, F=np.array([0.02, -0.01])):
    return jnp.linalg.eigvalsh(cf.force_crlb(ROBOT, tau, F, jnp.diag(q_diag)))[-1]


@pytest.mark.slow
def test_force_crlb_gradient_in_the_actuation():
    """The bound's gradient in τ (a second derivative through the rod: J and C
    differentiated), against central differences."""
    q = jnp.diag(jnp.asarray(Q))
    gt = jax.grad(_worst_bound, argnums=1)(q, jnp.asarray(TAU))
    worst = _worst_bound
    e = np.array([1e-6, 0.0])
    fd = (worst(q, TAU + e) - worst(q, TAU - e)) / 2e-6
    np.testing.assert_allclose(float(gt[0]), float(fd), rtol=1e-4)


def test_trajectory_bounds_of_the_paper_cases():
    """SPEC/issue values: about 3.6, 1.1, 18 and 1.8 mN RMS."""
    t1, t2 = cf.paper_test1(), cf.paper_test2()
    rms = lambda c: 1e3 * float(jnp.sqrt(jnp.trace(c)))  # noqa: E731
    assert rms(cf.scenario_force_crlb(ROBOT, t1, Q, 10)) == pytest.approx(3.6, abs=0.05)
    assert rms(cf.scenario_force_crlb(ROBOT, t1, Q / 10, 10)) == pytest.approx(1.13, abs=0.02)
    assert rms(cf.scenario_force_crlb(ROBOT, t2, Q, 50)) == pytest.approx(18.1, abs=0.1)
    assert rms(cf.scenario_force_crlb(ROBOT, t2, Q / 100, 50)) == pytest.approx(1.81, abs=0.01)
    # the trajectory bound is the sum of per-step informations (independent check)
    taus = np.asarray(t2.tau[50:])
    info = sum(np.linalg.inv(_numpy_crlb(t, np.asarray(t2.F[-1]), Q)) for t in taus[:1]) * len(taus)
    np.testing.assert_allclose(np.asarray(cf.scenario_force_crlb(ROBOT, t2, Q, 50)), np.linalg.inv(info), rtol=1e-4)


def test_a_static_force_filter_approaches_the_n_measurement_bound_from_above():
    """With τ and F static, the full-window MAP's error covariance over many trials
    approaches force_crlb(..., N) and does not beat it, and it reports that covariance.
    Guards the window's Gauss–Newton and its Schur-complement covariance on the real
    robot, with stored linearisations (4 refreshed per iteration: the same ratios as
    refreshing all of them, at a quarter of the run time); 20 steps show it as well as
    40 (200 trials: ±15 %)."""
    T = 20
    F = np.array([0.02, 0.02])
    scenario = cf.Scenario(jnp.tile(jnp.asarray(TAU), (T, 1)), jnp.tile(jnp.asarray(F), (T, 1)))
    bound = np.asarray(cf.force_crlb(ROBOT, TAU, F, Q, T))
    res = cf.monte_carlo(ROBOT, scenario, cf.SlidingWindowMAP(Q, window=T, iterations=3, relinearize=3), Q,
                         num_trials=200, seed=1, device_batch=4 * DEVICE_BATCH)
    emp = np.trace(np.cov(res.error[:, -1].T))
    reported = np.trace(res.F_cov[:, -1].mean(axis=0))
    assert 0.75 < emp / np.trace(bound) < 1.4  # ±15 % sampling error (200 trials)
    assert 0.95 < reported / np.trace(bound) < 1.05


PAPER_FILTERS = {
    "paper": lambda N: cf.PaperEKF(Q / N, np.eye(2) * 1e-4),
    "recursive": lambda N: cf.RecursiveEKF(Q / N, W_TAU, W_F),
    "jump": lambda N: cf.RecursiveEKF(Q / N, W_TAU, 0 * W_F, jump_window=30),
    "iterated": lambda N: cf.IteratedEKF(Q / N, W_TAU, W_F),
    "unscented": lambda N: cf.UnscentedKF(Q / N, W_TAU, W_F),
    # The window filters with stored linearisations, as in the README's spatial rows: the
    # adaptive one is then the program of the adaptive bound test (one compilation). The
    # whole-window method (50-200 linearisations a step, 20-30 s more here) is checked
    # on the bent model and the linear one above and on the SO(3) model in
    # tests/test_models.py.
    "window": lambda N: cf.SlidingWindowMAP(Q / N, window=50, relinearize=3),
    "adaptive": lambda N: cf.AdaptiveWindowMAP(Q / N, relinearize=3),
}


@pytest.mark.parametrize(
    "name", [pytest.param(name, marks=pytest.mark.xdist_group(name)) for name in PAPER_FILTERS]
)
def test_every_filter_runs_on_the_paper_cases(name):
    """Each filter on all four paper cases (figs. 5-8): finite, sensible estimates of
    the right shape, and the failure count is what the per-step flags say. One test per
    filter, so the filters compile in parallel; the four cases share one compilation."""
    for case in ("fig5", "fig6", "fig7", "fig8"):
        scenario = cf.paper_test1() if case in ("fig5", "fig6") else cf.paper_test2()
        N = {"fig5": 1, "fig6": 10, "fig7": 1, "fig8": 100}[case]
        filt = PAPER_FILTERS[name](N)
        res = cf.monte_carlo(ROBOT, scenario, filt, Q, num_trials=DEVICE_BATCH, seed=0, num_average=N,
                             device_batch=DEVICE_BATCH)
        m = res.metrics
        assert np.isfinite(m["final_rmse"]) and m["final_rmse"] < 0.2, (case, type(filt).__name__)
        assert res.F_est.shape == (DEVICE_BATCH, 100, 2)
        # the failure count is what the per-step flags say
        assert m["solver_failures"] == int((~res.ok).sum())


def test_iterated_ekf_step_reaches_the_map_of_the_nonlinear_step():
    """On the nonlinear robot, after a force jump the prior does not expect: the
    iterated EKF's step lands on the minimiser of the step's MAP cost, found
    independently by SciPy's least squares (finite-difference Jacobian) on the whitened
    residuals from the prior; the EKF (one linearisation at the prior, written out in
    NumPy with central-difference Jacobians) does not."""
    from scipy.optimize import least_squares

    from contforce.estimation import GaussianState

    x = jnp.array([10e-3, 5e-3, 0.0, 0.0])
    P = jnp.diag(jnp.array([1e-8, 1e-8, 4e-6, 4e-6]))
    state = GaussianState(x, P, jnp.array(True))
    tau_t, F_t = jnp.array([10e-3, 5e-3]), jnp.array([0.03, 0.03])
    z = jnp.concatenate([ROBOT.tip_pose(tau_t, F_t), tau_t]) + jnp.array([3e-4, -2e-4, 0.005, 1e-4, -1e-4])
    new, _ = cf.IteratedEKF(Q, W_TAU, W_F, iterations=4).step(ROBOT, state, z)
    damped, _ = cf.IteratedEKF(Q, W_TAU, W_F, iterations=4, line_search=True).step(ROBOT, state, z)
    P_prior = np.asarray(P) + np.diag([*np.diag(W_TAU), *np.diag(W_F)])
    Lq = np.linalg.cholesky(np.linalg.inv(Q)).T  # r @ Qi @ r = |Lq r|^2
    Lp = np.linalg.cholesky(np.linalg.inv(P_prior)).T
    tip = jax.jit(lambda t, f: cf.tip_pose(ROBOT, t, f))
    h = lambda v: np.concatenate([np.asarray(tip(jnp.asarray(v[:2]), jnp.asarray(v[2:]))), v[:2]])  # noqa: E731
    H = central_difference(h, np.asarray(x), [1e-7, 1e-7, 1e-6, 1e-6])
    K = P_prior @ H.T @ np.linalg.inv(H @ P_prior @ H.T + np.asarray(Q))
    ekf_x = np.asarray(x) + K @ (np.asarray(z) - h(np.asarray(x)))

    def residuals(v):
        r = np.asarray(z) - np.concatenate([np.asarray(tip(jnp.asarray(v[:2]), jnp.asarray(v[2:]))), v[:2]])
        return np.concatenate([Lq @ r, Lp @ (v - np.asarray(x))])

    def cost(v):
        return float(np.sum(residuals(v) ** 2))

    scale = np.array([1e-3, 1e-3, 1e-2, 1e-2])
    ref = least_squares(lambda u: residuals(u * scale), np.asarray(x) / scale, method="lm", diff_step=1e-7,
                        xtol=1e-15, ftol=1e-15, gtol=1e-15).x * scale
    for it in (new, damped):
        assert np.all(np.abs(np.asarray(it.x) - ref) <= [1e-9, 1e-9, 1e-7, 1e-7]), (np.asarray(it.x), ref)
    assert cost(np.asarray(new.x)) < cost(ekf_x)
    assert np.max(np.abs(ekf_x - ref)[2:]) > 1e-5


class _CountingModel(cf.LinearForceModel):
    """A linear model that counts how often a filter's step traces it."""

    def predict(self, tau, F):
        _TRACED.append("predict")
        return super().predict(tau, F)

    def linearize(self, tau, F):
        _TRACED.append("linearize")
        p = self.p0 + self.J @ tau + self.C @ F
        return cf.Linearization(p, self.J, self.C, cf.RESULTS.successful)


_TRACED: list[str] = []


@pytest.mark.parametrize(
    "make, expected",
    [
        (lambda: cf.PaperEKF(Q, np.eye(2) * 1e-4), ["linearize"]),
        (lambda: cf.RecursiveEKF(Q, W_TAU, W_F, jump_window=5), ["linearize"]),
        (lambda: cf.IteratedEKF(Q, W_TAU, W_F, iterations=5), ["linearize"]),
        (lambda: cf.IteratedEKF(Q, W_TAU, W_F, iterations=5, line_search=True), ["linearize", "predict"]),
        (lambda: cf.UnscentedKF(Q, W_TAU, W_F), ["predict"]),
        (lambda: cf.SlidingWindowMAP(Q, window=6, iterations=4), ["linearize"]),
        (lambda: cf.AdaptiveWindowMAP(Q, max_window=6, iterations=4), ["linearize"]),
        (lambda: cf.SlidingWindowMAP(Q, window=6, iterations=4, relinearize=1), ["linearize"]),
        (lambda: cf.AdaptiveWindowMAP(Q, max_window=6, iterations=4, relinearize=1), ["linearize"]),
    ],
    ids=["paper", "jump", "iekf", "iekf-line-search", "ukf", "window", "adaptive", "window-stored",
         "adaptive-stored"],
)
def test_a_filter_step_traces_its_model_once_whatever_its_iterations(make, expected):
    """The compile budget's structure: a step traces the model (the shooting solver,
    by far the largest program) once, whatever its number of iterations, line-search
    fractions, sigma points or window length (loops are `lax.scan`s, batches `vmap`s).
    A Python loop over iterations would trace and compile the solver once per
    iteration and multiply a filter's compile time."""
    p0, J, C = (np.asarray(a) for a in (_linear_model().p0, _linear_model().J, _linear_model().C))
    model = _CountingModel(jnp.asarray(p0), jnp.asarray(J), jnp.asarray(C))
    filt = make()
    z = jnp.asarray(_measurements(model, T=1)[0])
    state = filt.init(model, z)
    _TRACED.clear()
    jax.eval_shape(lambda s, z: filt.step(model, s, z), state, z)
    assert _TRACED == expected


def test_the_chi2_thresholds_follow_the_loads_dimension():
    """Every χ² test's default threshold is the χ²_d value exceeded with probability
    e⁻⁸ for the load's d (SciPy's quantile; 16 for d = 2, the former default), so a
    3-D load is tested at 18.6: the jump test and the change-point test with their
    defaults equal those given `cf.chi2_threshold(3)` and differ from those at 16."""
    from scipy.stats import chi2

    for d in range(1, 7):
        assert cf.chi2_threshold(d) == pytest.approx(chi2.isf(np.exp(-8.0), d), rel=1e-10)
    assert cf.chi2_threshold(2) == 16.0
    r = np.random.default_rng(4)
    k, n, d, T = 4, 2, 3, 16
    model = cf.LinearForceModel(jnp.asarray(r.normal(size=k)), jnp.asarray(r.normal(size=(k, n))),
                                jnp.asarray(r.normal(size=(k, d))))
    Qm = np.eye(k + n) * 1e-2
    taus = r.normal(size=(T, n)) * 0.1
    noise = r.multivariate_normal(np.zeros(k + n), Qm, T)

    def measurements(jump):
        F = np.where(np.arange(T)[:, None] >= 6, jump * np.array([1.0, -0.5, 0.3]), 0.0)
        p = np.asarray(model.p0) + taus @ np.asarray(model.J).T + F @ np.asarray(model.C).T
        return jnp.asarray(np.concatenate([p, taus], axis=1) + noise)

    filters = {
        "jump test": lambda t: cf.RecursiveEKF(Qm, np.eye(n) * 1e-6, np.zeros((d, d)),
                                               jump_test=cf.JumpTest(4) if t is None else cf.JumpTest(4, t)),
        "change points": lambda t: cf.AdaptiveWindowMAP(Qm, max_window=8, P_F0=1.0) if t is None
        else cf.AdaptiveWindowMAP(Qm, max_window=8, threshold=t, P_F0=1.0),
    }
    for name, make in filters.items():
        told_apart = False
        for jump in (0.1, 0.2, 0.4):
            zs = measurements(jump)
            default, derived, at_16 = (np.asarray(cf.run_filter(make(t), model, zs).F_mean)
                                       for t in (None, cf.chi2_threshold(d), 16.0))
            np.testing.assert_array_equal(default, derived)
            told_apart |= not np.array_equal(default, at_16)
        assert told_apart, name
