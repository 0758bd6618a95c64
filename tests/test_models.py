"""Every layer on a second model that is not the planar rod: a linear model with three
actuators, a 3-D force and an output [position (3); rotation on SO(3), stored as a
unit quaternion (4)], so that a hard-wired dimension or a `z - h` on a rotation fails.

The independent answer: the model's rotation turns about one fixed axis u,
R = Exp(u (jᵀτ + cᵀF)) R0, and the test's rotation noise lies along u too, so every
residual Log(R_z R_hᵀ) is exactly u times a difference of angles. Then each filter on
the SO(3) model must give the numbers of the same filter on its Euclidean twin (the
rotation replaced by its rotation vector), whose recursive EKF is the exact Kalman
filter written out in NumPy here. R0 is a large rotation (2.5 rad), where quaternion
or rotation-vector subtraction is far from the manifold residual.
"""

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
import pytest

import contforce as cf
from helpers import exact_kalman

N_ACT, D = 3, 3
RNG = np.random.default_rng(7)
AXIS = np.array([2.0, -1.0, 2.0]) / 3.0
J_POS = RNG.normal(0, 1.0, (3, N_ACT)) * 1e-2
C_POS = RNG.normal(0, 1.0, (3, D)) * 2e-2
J_ROT = RNG.normal(0, 1.0, N_ACT) * 0.5
C_ROT = RNG.normal(0, 1.0, D) * 0.5
J = np.vstack([J_POS, np.outer(AXIS, J_ROT)])
C = np.vstack([C_POS, np.outer(AXIS, C_ROT)])
with cf.core.standard_promotion():  # jaxlie mixes integer and float arrays
    R0 = jaxlie.SO3.exp(jnp.array([0.3, 2.4, -0.6]))
POS0 = np.array([0.01, -0.02, 0.2])
SIG = np.array([1e-3, 1e-3, 1e-3, 0.02, 0.02, 0.02, 0.05, 0.05, 0.05])
Q = np.diag(SIG**2)
SPACE = cf.ProductSpace(cf.Euclidean(("x", "y", "z")), cf.SO3())
SO3_MODEL = cf.LinearForceModel(jnp.concatenate([jnp.asarray(POS0), R0.wxyz]), jnp.asarray(J), jnp.asarray(C),
                                SPACE, ("Fx", "Fy", "Fz"))
TWIN = cf.LinearForceModel(jnp.asarray(np.concatenate([POS0, np.zeros(3)])), jnp.asarray(J), jnp.asarray(C))
W_TAU = np.eye(N_ACT) * 0.01**2
W_F = np.eye(D) * 0.005**2
P_F0 = np.eye(D) * 0.1**2
T = 12


def _twin_measurements(seed=0):
    rng = np.random.default_rng(seed)
    taus = 0.2 + np.cumsum(rng.normal(0, 0.02, (T, N_ACT)), axis=0)
    F = np.array([0.05, -0.03, 0.02]) + np.cumsum(rng.normal(0, 0.004, (T, D)), axis=0)
    h = np.asarray(TWIN.p0)[None] + taus @ J.T + F @ C.T
    noise_pos = rng.normal(0, SIG[0], (T, 3))
    noise_angle = rng.normal(0, SIG[3], T)
    noise_tau = rng.normal(0, SIG[6], (T, N_ACT))
    z = np.concatenate([h[:, :3] + noise_pos, h[:, 3:] + noise_angle[:, None] * AXIS, taus + noise_tau], axis=1)
    return z


def _so3_measurements(z_twin):
    with cf.core.standard_promotion():
        rot = jax.vmap(lambda phi: (jaxlie.SO3.exp(phi) @ R0).wxyz)(jnp.asarray(z_twin[:, 3:6]))
    return np.concatenate([z_twin[:, :3], np.asarray(rot), z_twin[:, 6:]], axis=1)


def _exact_kalman(zs):
    h0 = np.concatenate([np.asarray(TWIN.p0), np.zeros(N_ACT)])
    return exact_kalman(J, C, h0, Q, W_TAU, W_F, P_F0, zs)


FILTERS = {
    "paper": lambda: cf.PaperEKF(Q, np.eye(D) * 0.01**2),
    "recursive": lambda: cf.RecursiveEKF(Q, W_TAU, W_F, P_F0=P_F0),
    "jump": lambda: cf.RecursiveEKF(Q, W_TAU, 0.0, P_F0=P_F0, jump_window=4, jump_threshold=2.0),
    "iterated": lambda: cf.IteratedEKF(Q, W_TAU, W_F, P_F0=P_F0, iterations=2, line_search=True),
    "unscented": lambda: cf.UnscentedKF(Q, W_TAU, W_F, P_F0=P_F0),
    "window": lambda: cf.SlidingWindowMAP(Q, window=5),
    "adaptive": lambda: cf.AdaptiveWindowMAP(Q, max_window=6, threshold=2.0, levels=2),
    # the stored linearisations' residuals on the manifold (z ⊖ h at the stored point)
    "adaptive-stored": lambda: cf.AdaptiveWindowMAP(Q, max_window=6, threshold=2.0, levels=2, relinearize=1),
}


def test_the_model_describes_its_measurement():
    space = SO3_MODEL.measurement_space
    assert (space.size, space.dim) == (3 + 4 + N_ACT, 3 + 3 + N_ACT)
    assert SO3_MODEL.load_dim == D and SO3_MODEL.num_actuators == N_ACT
    assert cf.sensor_names(SO3_MODEL) == ("x", "y", "z", "phi_x", "phi_y", "phi_z", "tau1", "tau2", "tau3")
    # the tangent Jacobians of the retraction (jax.jacfwd) are J and C themselves here
    lin = SO3_MODEL.linearize(jnp.full(N_ACT, 0.2), jnp.array([0.05, -0.03, 0.02]))
    np.testing.assert_allclose(np.asarray(lin.J), J, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(lin.C), C, rtol=1e-12, atol=1e-15)
    # and they are the central differences of the manifold residual
    tau, F = jnp.full(N_ACT, 0.2), jnp.array([0.05, -0.03, 0.02])
    h0 = SO3_MODEL.predict(tau, F).value
    e = 1e-6
    fd = np.stack([(SPACE.residual(SO3_MODEL.predict(tau, F + e * v).value, h0)
                    - SPACE.residual(SO3_MODEL.predict(tau, F - e * v).value, h0)) / (2 * e)
                   for v in jnp.eye(D)], axis=1)
    np.testing.assert_allclose(fd, C, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("name", list(FILTERS))
def test_every_filter_on_the_so3_model_equals_its_euclidean_twin(name):
    z_twin = _twin_measurements()
    z_so3 = _so3_measurements(z_twin)
    filt = FILTERS[name]()
    on_so3 = jax.jit(lambda zs: cf.run_filter(filt, SO3_MODEL, zs))(jnp.asarray(z_so3))
    on_twin = jax.jit(lambda zs: cf.run_filter(filt, TWIN, zs))(jnp.asarray(z_twin))
    assert np.asarray(on_so3.F_mean).shape == (T, D) and np.asarray(on_so3.F_cov).shape == (T, D, D)
    assert bool(jnp.all(on_so3.ok)) and bool(jnp.all(on_twin.ok))
    np.testing.assert_allclose(np.asarray(on_so3.F_mean), np.asarray(on_twin.F_mean), rtol=1e-8, atol=1e-11)
    np.testing.assert_allclose(np.asarray(on_so3.F_cov), np.asarray(on_twin.F_cov), rtol=1e-7, atol=1e-14)
    if name == "recursive":
        for t, (x, P) in enumerate(_exact_kalman(z_twin)):
            np.testing.assert_allclose(np.asarray(on_so3.F_mean[t]), x, rtol=1e-8, atol=1e-11)
            np.testing.assert_allclose(np.asarray(on_so3.F_cov[t]), P, rtol=1e-7, atol=1e-14)


def test_a_residual_by_subtraction_is_wrong_on_the_rotation():
    """The guard the twin test relies on: at R0, subtracting stored coordinates is far
    from the manifold residual (so a filter that did it would fail the test above)."""
    z = _so3_measurements(_twin_measurements())[0]
    h = np.asarray(SO3_MODEL.measurement(SO3_MODEL.predict(jnp.asarray(z[7:]), jnp.zeros(D)).value,
                                         jnp.asarray(z[7:])))
    r = np.asarray(SO3_MODEL.residual(jnp.asarray(z), jnp.asarray(h)))
    assert r.shape == (9,)
    def rotvec(q):
        with cf.core.standard_promotion():
            return np.asarray(jaxlie.SO3(jnp.asarray(q)).log())

    assert np.linalg.norm((rotvec(z[3:7]) - rotvec(h[3:7])) - r[3:6]) > 0.1 * np.linalg.norm(r[3:6])


def test_the_bounds_on_the_so3_model():
    tau, F = jnp.full(N_ACT, 0.2), jnp.array([0.05, -0.03, 0.02])
    A = np.block([[J, C], [np.eye(N_ACT), np.zeros((N_ACT, D))]])
    ref = np.linalg.inv(A.T @ np.linalg.inv(Q) @ A)[N_ACT:, N_ACT:]
    np.testing.assert_allclose(np.asarray(cf.force_crlb(SO3_MODEL, tau, F, Q)), ref, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(cf.force_crlb(SO3_MODEL, tau, F, Q, 10)), ref / 10, rtol=1e-9)
    taus = jnp.stack([tau, tau + 0.1, tau - 0.1])
    np.testing.assert_allclose(np.asarray(cf.trajectory_force_crlb(SO3_MODEL, taus, F, Q)), ref / 3, rtol=1e-9)
    sig = jnp.asarray(SIG)
    worst = float(cf.worst_force_sigma(SO3_MODEL, tau, F, sig))
    assert worst == pytest.approx(np.sqrt(np.linalg.eigvalsh(ref).max()), rel=1e-9)
    dirs = cf.sensable_directions(SO3_MODEL, tau, F, sig)
    assert np.asarray(dirs.sigma).shape == (D,) and np.asarray(dirs.compliance_directions).shape == (D, 3)
    p, S = cf.pose_from_force_uncertainty(SO3_MODEL, tau, F, P_F0)
    assert p.shape == (7,) and np.allclose(np.asarray(S), C @ P_F0 @ C.T, rtol=1e-12)


def test_the_monte_carlo_on_the_so3_model():
    """`cf.monte_carlo` draws rotation noise on the manifold (unit quaternions, the
    told covariance in the tangent space), and a static force's RMSE from the recursive
    EKF with no force random walk approaches the trajectory Cramér–Rao bound."""
    steps = 20
    taus = 0.2 + 0.1 * np.sin(np.arange(steps) / 3.0)[:, None] * np.array([1.0, -0.5, 0.3])
    F = np.tile([0.05, -0.03, 0.02], (steps, 1))
    scenario = cf.Scenario(jnp.asarray(taus), jnp.asarray(F), name="so3-static")
    z_true, ok = cf.true_measurements(SO3_MODEL, scenario)
    assert z_true.shape == (steps, 10) and bool(jnp.all(ok))
    zs = cf.trial_measurements(z_true, jnp.asarray(Q), 100.0, 3, 0, SO3_MODEL.measurement_space)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(zs[:, 3:7]), axis=1), 1.0, atol=1e-12)
    # the mean of 100 measurements per step, the filter told Q/100
    filt = cf.RecursiveEKF(Q / 100, W_TAU, 0.0, P_F0=P_F0)
    res = cf.monte_carlo(SO3_MODEL, scenario, filt, Q, num_trials=96, seed=3, batch_size=48, num_average=100)
    assert res.F_est.shape == (96, steps, D) and res.metrics["solver_failures"] == 0
    np.testing.assert_allclose(res.F_est[0], np.asarray(cf.run_filter(filt, SO3_MODEL, zs).F_mean), rtol=1e-12)
    bound = float(cf.rms(cf.trajectory_force_crlb(SO3_MODEL, jnp.asarray(taus), jnp.asarray(F[-1]), Q / 100)))
    # the prior (0.1 N per axis) is weak: the filter's final RMSE is the bound's, within
    # the Monte Carlo error of 96 trials in 3-D (about ±10%)
    assert 0.75 < res.metrics["final_rmse"] / bound < 1.25
    assert res.metrics["nees_bounds"][0] < res.metrics["final_nees"] < res.metrics["nees_bounds"][1] + 0.5


SO3_SWEEP = """
[sweep]
trials = 8
seed = 5
chunk_trials = 8
device_batch = 2

[robot]
model = "linear-so3-test"

[scenarios.hold]
steps = 10
tau_mNm = [{ kind = "hold", value = [200.0, 200.0, 200.0] }]
force_mN = [{ kind = "step", at = 3, value = [50.0, -30.0, 20.0] }]

[defaults]
scenario = "hold"
sensor_covariance = [
  [1e-6, 0, 0, 0, 0, 0, 0, 0, 0], [0, 1e-6, 0, 0, 0, 0, 0, 0, 0], [0, 0, 1e-6, 0, 0, 0, 0, 0, 0],
  [0, 0, 0, 4e-4, 0, 0, 0, 0, 0], [0, 0, 0, 0, 4e-4, 0, 0, 0, 0], [0, 0, 0, 0, 0, 4e-4, 0, 0, 0],
  [0, 0, 0, 0, 0, 0, 2.5e-3, 0, 0], [0, 0, 0, 0, 0, 0, 0, 2.5e-3, 0], [0, 0, 0, 0, 0, 0, 0, 0, 2.5e-3]]
Sigma_F = [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-4]]
process_tau_sigma_mNm = 10.0

[[case]]
name = "so3"
filter = "window"
average = 4
"""


def test_contforce_sweep_on_the_so3_model(tmp_path, run_cli):
    """`contforce sweep` on a model registered by name (one entry in the registry; no
    other code): its summary is `cf.monte_carlo`'s for the same configuration and seed,
    and its store holds 3-D forces."""
    import csv

    import xarray as xr

    from contforce.apps import ModelEntry, register_model
    from contforce.apps.commands.sweep import parse_config
    from contforce.apps.commands.sweep import Prepared

    register_model(ModelEntry(name="linear-so3-test", build=lambda keys: SO3_MODEL))
    cfg = tmp_path / "so3.toml"
    cfg.write_text(SO3_SWEEP)
    out = tmp_path / "so3"
    status, _, err = run_cli("sweep", cfg, "--out", out, "--no-progress", "--devices", 1)
    assert status == 0, err
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["name"] for r in rows] == ["so3"]
    for row, item in zip(rows, Prepared(parse_config(SO3_SWEEP)).items):
        m = cf.monte_carlo(SO3_MODEL, item["scenario"], item["filter"], item["Q"], num_trials=8, seed=5,
                           num_average=4, device_batch=2).metrics
        assert row["solver_failures"] == "0"
        assert float(row["final_force_rmse_mN"]) == pytest.approx(m["final_rmse"] * 1e3, rel=1e-12)
        assert float(row["final_nees"]) == pytest.approx(m["final_nees"], rel=1e-10)
    ds = xr.open_zarr(out / "results.zarr")
    assert ds["F_est"].shape == (1, 8, 10, 3) and list(ds["component"].values) == ["Fx", "Fy", "Fz"]
    # a model without σ keys needs the matrix, and a wrong-sized one is named
    bad = SO3_SWEEP.replace("sensor_covariance = [", "sensor_covariance_x = [")
    cfg.write_text(bad)
    status, _, err = run_cli("sweep", cfg, "--out", tmp_path / "bad")
    assert status == 2 and "sensor_covariance_x" in err


def test_reprs_show_values():
    """A robot prints its parameters' values (SI), and a result its outcome."""
    planar, spatial = repr(cf.PlanarTendonRobot()), repr(cf.SpatialTendonRobot())
    assert "0.242" in planar and "2.1e+11" in planar and "f64[]" not in planar
    assert "0.242" in spatial and "0.008" in spatial and "f64[" not in spatial
    assert "successful" in repr(cf.RESULTS.successful)
    assert "did not converge" in repr(cf.RESULTS.newton_max_steps_reached)
