"""Model uncertainty in the filters (`cf.calibration.UncertainModel`): estimating the
parameters with the load is the joint Kalman filter, considering them is the
Schmidt–Kalman filter; both against NumPy on a linear model with an uncertain bias."""

import jax.numpy as jnp
import numpy as np
import pytest

import contforce as cf
from contforce import calibration as cal
from helpers import PAPER_Q as Q, PAPER_ROBOT as ROBOT, PAPER_TAU as TAU, exact_kalman, random_walk_start

W_TAU = np.eye(2) * (0.5e-3) ** 2
W_F = np.eye(2) * (2e-3) ** 2
P_F0 = np.eye(2) * 0.1**2
#: An uncertain bias of the output (x, y, θ): the linear model's p0 shifted.
BIAS_SIGMA = np.array([1e-3, 2e-3, 0.01])
BIAS = np.array([1.5e-3, -1e-3, 0.012])


def _models():
    linear = cf.LinearForceModel.about(ROBOT, TAU, np.array([0.02, 0.01]))
    bias = cal.Offset(lambda m: m.p0, BIAS_SIGMA, name="bias")
    return linear, cal.UncertainModel(linear, [bias])


def _measurements(linear, T=12, seed=1):
    """Measurements of the linear model whose output carries the bias `BIAS`."""
    rng = np.random.default_rng(seed)
    taus = TAU + np.cumsum(rng.normal(0, 0.4e-3, (T, 2)), axis=0)
    F = np.array([0.03, 0.02]) + np.cumsum(rng.normal(0, 1e-3, (T, 2)), axis=0)
    p0, J, C = (np.asarray(a) for a in (linear.p0, linear.J, linear.C))
    z = np.concatenate([p0 + BIAS + taus @ J.T + F @ C.T, taus], axis=1)
    return z + rng.multivariate_normal(np.zeros(5), Q, T)


def _schmidt_kalman(J, C, B, h0, zs, Sigma):
    """The Schmidt–Kalman (consider) filter written out with NumPy in its classic
    form (Schmidt 1966): state x = [τ, F] estimated, bias p considered, P_xx, P_xp
    and P_pp = Σ carried; the gain is the optimal one for x alone."""
    n = J.shape[1]
    Hx, x, Pxx, W = random_walk_start(J, C, Q, W_TAU, W_F, P_F0, zs)
    Hp = np.vstack([B, np.zeros((n, B.shape[1]))])
    Pxp = np.zeros((x.shape[0], B.shape[1]))
    out = []
    for t, z in enumerate(zs):
        if t > 0:
            Pxx = Pxx + W
        S = Hx @ Pxx @ Hx.T + Hx @ Pxp @ Hp.T + Hp @ Pxp.T @ Hx.T + Hp @ Sigma @ Hp.T + Q
        K = (Pxx @ Hx.T + Pxp @ Hp.T) @ np.linalg.inv(S)
        x = x + K @ (z - h0 - Hx @ x)
        Pxx = Pxx - K @ S @ K.T
        Pxp = Pxp - K @ (Hx @ Pxp + Hp @ Sigma)
        out.append((x[n:].copy(), Pxx[n:, n:].copy(), Pxp[n:].copy()))
    return out


FILTERS = {
    "ekf": lambda: cf.RecursiveEKF(Q, W_TAU, W_F, P_F0=P_F0),
    "iekf": lambda: cf.IteratedEKF(Q, W_TAU, W_F, P_F0=P_F0, iterations=2),
    "ukf": lambda: cf.UnscentedKF(Q, W_TAU, W_F, P_F0=P_F0),
}


@pytest.mark.parametrize("name", FILTERS)
def test_estimating_the_parameters_is_the_joint_kalman_filter(name):
    linear, model = _models()
    zs = _measurements(linear)
    filt = cal.EstimateParameters(random_walk=1e-4).filter(FILTERS[name](), model)
    steps = cf.run_filter(filt, model, jnp.asarray(zs))
    p0, J, C = (np.asarray(a) for a in (linear.p0, linear.J, linear.C))
    C_joint = np.hstack([C, np.eye(3)])  # the bias enters the output as it is
    W_joint = np.diag([*np.diag(W_F), *([1e-8] * 3)])
    P_joint = np.diag([*np.diag(P_F0), *BIAS_SIGMA**2])
    reference = exact_kalman(J, C_joint, np.concatenate([p0, np.zeros(2)]), Q, W_TAU, W_joint, P_joint, zs)
    for t, (mean, cov) in enumerate(reference):
        np.testing.assert_allclose(np.asarray(steps.F_mean[t]), mean, rtol=1e-7, atol=1e-11)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t]), cov, rtol=1e-6, atol=1e-15)


@pytest.mark.parametrize("name", FILTERS)
def test_considering_the_parameters_is_the_schmidt_kalman_filter(name):
    linear, model = _models()
    zs = _measurements(linear)
    filt = cal.ConsiderParameters().filter(FILTERS[name](), model)
    steps = cf.run_filter(filt, model, jnp.asarray(zs))
    p0, J, C = (np.asarray(a) for a in (linear.p0, linear.J, linear.C))
    reference = _schmidt_kalman(J, C, np.eye(3), np.concatenate([p0, np.zeros(2)]), zs, np.diag(BIAS_SIGMA**2))
    for t, (mean, cov, cross) in enumerate(reference):
        np.testing.assert_allclose(np.asarray(steps.F_mean[t, :2]), mean[-2:], rtol=1e-7, atol=1e-11)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t, :2, :2]), cov[-2:, -2:], rtol=1e-6, atol=1e-15)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t, :2, 2:]), cross[-2:], rtol=1e-6, atol=1e-15)
        # the considered bias: its mean and covariance never move
        np.testing.assert_array_equal(np.asarray(steps.F_mean[t, 2:]), 0.0)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t, 2:, 2:]), np.diag(BIAS_SIGMA**2), rtol=1e-12)


def test_a_sliding_window_considering_the_parameters_is_the_consider_batch():
    """The sliding window considering the bias (`ConsiderParameters` on a
    `SlidingWindowMAP`), on the linear model: at every step its estimate is the batch
    MAP of the window's measurements with the bias at its mean, and its covariance the
    consider covariance of that linear estimator x = M z, the posterior's plus
    M H_u Σ_u H_uᵀ Mᵀ, written out in NumPy; the bias keeps its mean and covariance."""
    linear, model = _models()
    K, T = 5, 8
    zs = _measurements(linear, T=T)
    filt = cal.ConsiderParameters().filter(cf.SlidingWindowMAP(Q, window=K, P_F0=P_F0, iterations=2), model)
    steps = cf.run_filter(filt, model, jnp.asarray(zs))
    p0, J, C = (np.asarray(a) for a in (linear.p0, linear.J, linear.C))
    for t in range(T):
        rows = zs[max(0, t - K + 1):t + 1]
        N = len(rows)
        # unknowns x = [τ_1 … τ_N, F]; each row z = [p0 + J τ_i + C F + u; τ_i] + v
        H = np.zeros((5 * N, 2 * N + 2))
        H_u = np.zeros((5 * N, 3))
        for i in range(N):
            H[5 * i:5 * i + 3, 2 * i:2 * i + 2], H[5 * i:5 * i + 3, -2:] = J, C
            H[5 * i + 3:5 * i + 5, 2 * i:2 * i + 2] = np.eye(2)
            H_u[5 * i:5 * i + 3] = np.eye(3)
        W = np.kron(np.eye(N), np.linalg.inv(Q))
        prior = np.zeros((2 * N + 2, 2 * N + 2))
        prior[-2:, -2:] = np.linalg.inv(P_F0)
        info = H.T @ W @ H + prior
        M = np.linalg.solve(info, H.T @ W)  # the estimator: x = M (z − h0) (F's prior mean 0)
        h0 = np.concatenate([np.r_[p0, 0.0, 0.0]] * N)
        x = M @ (rows.reshape(-1) - h0)
        # the error's covariance: the posterior's (noise and prior) and the bias's through M
        cov = np.linalg.inv(info) + M @ H_u @ np.diag(BIAS_SIGMA**2) @ H_u.T @ M.T
        np.testing.assert_allclose(np.asarray(steps.F_mean[t, :2]), x[-2:], rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t, :2, :2]), cov[-2:, -2:], rtol=1e-6, atol=1e-15)
        np.testing.assert_array_equal(np.asarray(steps.F_mean[t, 2:]), 0.0)
        np.testing.assert_allclose(np.asarray(steps.F_cov[t, 2:, 2:]), np.diag(BIAS_SIGMA**2), rtol=1e-12)


def test_a_mismatch_monte_carlo_reports_the_scenarios_load():
    """The truth simulates, the filter's model filters, and only the scenario's d
    components come back; trial i is the filter on trial i's measurements of the
    truth."""
    linear, model = _models()
    truth = cal.SetupModel(cal.setup_at(model.setup, model.parameters, jnp.asarray(BIAS)))
    scenario = cf.Scenario(jnp.tile(jnp.asarray(TAU), (6, 1)), jnp.tile(jnp.array([0.03, 0.02]), (6, 1)), "static")
    filt = cal.ConsiderParameters().filter(FILTERS["ekf"](), model)
    mc = cf.monte_carlo(model, scenario, filt, Q, num_trials=3, seed=4, device_batch=8, truth=truth)
    assert mc.F_est.shape == (3, 6, 2) and mc.F_cov.shape == (3, 6, 2, 2)
    z_true, _ = cf.simulation.true_measurements(truth, scenario)
    zs = cf.simulation.trial_measurements(z_true, jnp.asarray(Q), 1.0, 4, 2, truth.measurement_space)
    direct = cf.run_filter(filt, model, zs)
    np.testing.assert_allclose(mc.F_est[2], np.asarray(direct.F_mean[:, :2]), rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="measure the same"):
        cf.monte_carlo(model, scenario, filt, Q, num_trials=1,
                       truth=cf.LinearForceModel(jnp.zeros(2), jnp.eye(2), jnp.eye(2)))


def test_bad_uncertain_models_and_treatments_are_refused():
    linear, model = _models()
    bias = model.parameters[0]
    with pytest.raises(ValueError, match="3 coordinates"):
        cal.UncertainModel(linear, [bias], sigma=[1.0, 2.0])
    with pytest.raises(ValueError, match="positive definite"):
        cal.UncertainModel(linear, [bias], covariance=np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="at least one"):
        cal.UncertainModel(linear, [])
    with pytest.raises(TypeError, match="cannot consider"):
        cal.ConsiderParameters().filter(cf.AdaptiveWindowMAP(Q, max_window=4), model)
    with pytest.raises(TypeError, match="needs an UncertainModel"):
        cal.EstimateParameters().filter(FILTERS["ekf"](), linear)
    with pytest.raises(ValueError, match="random_walk"):
        cal.EstimateParameters(random_walk=-1.0).filter(FILTERS["ekf"](), model)


# --- the commands: a mismatch study in `contforce sweep`, the parameters in `estimate` ---

MISMATCH = """
[sweep]
trials = 8
device_batch = 8
chunk_trials = 8

[[uncertainty.parameters]]
kind = "stiffness_scale"
sigma = 0.1
truth = 0.9

[defaults]
filter = "recursive"
scenario = "test1"
average = 10
jump_window = 10
process_force_sigma_mN = 0.0
{extra}
[[case]]
name = "nominal"

[[case]]
name = "estimate"
parameters = "estimate"

[[case]]
name = "consider"
parameters = "consider"
"""


@pytest.mark.parametrize("extra, message", [
    ("[[case]]\nname = 'w'\nfilter = 'adaptive'\nparameters = 'consider'\n", "needs a recursive filter"),
    ("[[case]]\nname = 'w'\nparameters = 'guess'\n", "parameters must be one of nominal, estimate, consider"),
    ("[[case]]\nname = 'w'\nparameters = 'estimate'\nparameter_walk = -1.0\n", "parameter_walk"),
])
def test_bad_uncertainty_configs_are_refused_naming_the_key(extra, message):
    from contforce.apps import ConfigError
    from contforce.apps.commands.sweep import parse_config

    with pytest.raises(ConfigError, match=message):
        parse_config(MISMATCH.format(extra=extra))
    for text, message in [
        ("[[case]]\nname = 'x'\nparameters = 'estimate'\n", "needs an \\[uncertainty\\] table"),
        ("[[uncertainty.parameters]]\nkind = 'sensor_frame'\n[[case]]\nname = 'x'\n", "kind must be one of"),
        ("[[uncertainty.parameters]]\nkind = 'stiffness_scale'\nsigma = 0.1\ntruth = -1.0\n[[case]]\nname = 'x'\n",
         "truth must be a positive scale"),
        ("[[uncertainty.parameters]]\nkind = 'stiffness_scale'\n[[case]]\nname = 'x'\n", "needs sigma"),
        ("[uncertainty]\nparams = 1\n[[case]]\nname = 'x'\n", "params"),
    ]:
        with pytest.raises(ConfigError, match=message):
            parse_config(text)


@pytest.mark.slow
def test_a_mismatch_sweep_shows_the_nominal_filter_inconsistent(tmp_path, run_cli):
    """The truth's stiffness 10 % below the model's (a 1σ error of its prior): the
    nominal filter's NEES is far outside its band, the parameter-estimating filter's
    is inside it with its RMSE near the bound with the stiffness unknown."""
    cfg = tmp_path / "mismatch.toml"
    cfg.write_text(MISMATCH.format(extra=""))
    status, out, err = run_cli("sweep", cfg, "--out", tmp_path / "out")
    assert status == 0, err
    import csv

    with open(tmp_path / "out" / "summary.csv", newline="") as f:
        rows = {r["name"]: r for r in csv.DictReader(f)}
    nominal, estimate, consider = (rows[k] for k in ("nominal", "estimate", "consider"))
    upper = float(estimate["nees_upper_95"])
    assert float(nominal["final_nees"]) > 20 * upper
    assert float(estimate["final_nees"]) < upper and float(estimate["rmse_to_crlb"]) < 1.5
    assert float(consider["final_nees"]) < 2 * upper
    assert nominal["parameters"] == "nominal" and consider["parameters"] == "consider"
