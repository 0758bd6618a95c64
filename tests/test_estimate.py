"""`contforce estimate`, run as a user would (in-process, through
`contforce.apps.cli.main`): a recorded log against the same filter run in Python,
and bad logs reported naming the line and column."""

import numpy as np
import pytest

pytestmark = pytest.mark.xdist_group("sweep")  # the sweep tests' worker: they share compilations


def read_csv(path):
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _write_log(path, rows, header="t,x,y,theta,tau1,tau2"):
    path.write_text(header + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))


@pytest.fixture(scope="module")
def simulated_log(tmp_path_factory):
    """A log of paper test 2 with the 100-average sensor (what an experimenter records)."""
    import jax
    import jax.numpy as jnp

    import contforce as cf

    robot = cf.PlanarTendonRobot()
    scenario = cf.paper_test2()
    z_true, _ = cf.true_measurements(robot, scenario)
    Q = np.diag([1e-6, 1e-6, np.radians(1.0) ** 2, 1e-6, 1e-6])
    z = np.asarray(cf.simulate_measurements(jax.random.PRNGKey(7), z_true, jnp.asarray(Q), 100))
    path = tmp_path_factory.mktemp("log") / "log.csv"
    _write_log(path, [[round(0.05 * i, 2), *r.tolist()] for i, r in enumerate(z)])
    # the same filter in Python, as the oracle
    steps = cf.run_filter(cf.RecursiveEKF(jnp.asarray(Q / 100), jnp.eye(2) * 0.5e-3**2, jnp.eye(2) * 2e-3**2),
                          robot, jnp.asarray(z))
    return path, np.asarray(steps.F_mean), np.asarray(steps.F_cov)


def test_estimate_from_a_log(tmp_path, run_cli, simulated_log):
    log, F_mean, F_cov = simulated_log
    cfg = tmp_path / "est.toml"
    cfg.write_text("[estimate]\naverage = 100\nfilter = 'paper'\n")
    out = tmp_path / "est"
    status, _, err = run_cli("estimate", log, "--out", out, "--filter", "recursive", "--config", cfg)
    assert status == 0, err
    rows = read_csv(out / "estimates.csv")
    assert len(rows) == 100 and rows[3]["t"] == "0.15"
    est = np.array([[float(r["Fx"]), float(r["Fy"])] for r in rows])
    np.testing.assert_allclose(est, F_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([float(r["var_Fy"]) for r in rows], F_cov[:, 1, 1], rtol=1e-9)
    assert all(r["ok"] == "1" for r in rows)
    # test 2 with the better sensor: the final estimate is near the true 100 mN per axis
    assert np.all(np.abs(est[-1] - 0.1) < 0.03)
    assert (out / "estimates.png").read_bytes()[:4] == b"\x89PNG"


BAD_LOGS = [
    ("t,x,y,theta,tau1", [[0, 1, 2, 3, 4]], "tau2"),
    ("t,x,y,theta,tau1,tau2", [[0, 0.2, 0.1, 0.5, 0.01, 0.005], [1, 0.2, "abc", 0.5, 0.01, 0.005]],
     "line 3, column 'y'"),
    ("t,x,y,theta,tau1,tau2", [[0, 0.2, 0.1, 0.5, 0.01, 0.005], [1, "nan", 0.1, 0.5, 0.01, 0.005]],
     "line 3, column 'x'"),
    ("t,x,y,theta,tau1,tau2", [[0, 0.2, 0.1, 0.5, 0.01, 0.005], [1, 0.2, 0.1, 0.5, 0.01, 0.005],
                               [0.5, 0.2, 0.1, 0.5, 0.01, 0.005]], "line 4"),
    ("t,x,y,theta,tau1,tau2", [], "no data rows"),
]


@pytest.mark.parametrize("header, rows, message", BAD_LOGS)
def test_bad_logs_are_reported_with_the_line(tmp_path, run_cli, header, rows, message):
    log = tmp_path / "bad.csv"
    _write_log(log, rows, header)
    status, _, err = run_cli("estimate", log, "--out", tmp_path / "o")
    assert status == 2
    assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


def test_estimate_bad_filter_name(tmp_path, run_cli, simulated_log):
    status, _, err = run_cli("estimate", simulated_log[0], "--out", tmp_path / "o", "--filter", "kalman")
    assert status == 2 and "--filter" in err and "kalman" in err


SPATIAL_HEADER = "t,x,y,z,qw,qx,qy,qz,T1,T2,T3,T4"
SPATIAL_ROW = [0.0, 0.05, 0.01, 0.23, 0.98, 0.0, 0.19899748742132398, 0.0, 1.0, 0.5, 0.2, 0.5]


@pytest.mark.parametrize("rows, header, message", [
    ([SPATIAL_ROW, [1.0, *SPATIAL_ROW[1:4], 0.9, *SPATIAL_ROW[5:]]], SPATIAL_HEADER,
     "line 3: (qw, qx, qy, qz) is not a unit quaternion: its norm is 0.92"),
    ([SPATIAL_ROW], SPATIAL_HEADER.replace(",qz", ""), "missing column(s) 'qz'"),
    ([SPATIAL_ROW[:-1]], SPATIAL_HEADER.replace(",T4", ""), "missing column(s) 'T4'"),
    ([[0.0] * 30 + [1.0, 0.3, 0.2, 0.3]], ",".join([f"{a}{k}" for k in range(1, 11) for a in "xyz"][:-1]
                                                   + ["x11", "T1", "T2", "T3", "T4"]), "missing column(s) 'z10'"),
])
def test_a_spatial_log_is_checked_before_any_work(tmp_path, run_cli, rows, header, message):
    """`contforce estimate` with `[robot] model = "spatial"`: the log's columns are the
    tip position, the orientation as a unit quaternion (world <- body) and the
    tensions; a quaternion off the unit sphere or a missing column exits 2 naming
    the line and column, before any filter runs. With the shape sensor the columns are
    the discs' points x1, y1, z1 … x10, y10, z10."""
    cfg = tmp_path / "spatial.toml"
    shape = header.startswith("x1,")
    cfg.write_text('[robot]\nmodel = "spatial"\n' + ('sensor = "shape"\n' if shape else ""))
    log = tmp_path / "bad.csv"
    _write_log(log, rows, header)
    status, _, err = run_cli("estimate", log, "--out", tmp_path / "o", "--config", cfg)
    assert status == 2 and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("mistake, column, reason", [
    ("mm", "x", "a log in mm"),
    ("mNm", "tau1", "a log in mN m"),
    ("deg", "theta", "a log in degrees"),
    ("ms", "t", "a log in milliseconds"),
])
def test_a_log_in_the_wrong_unit_is_refused_before_any_work(tmp_path, run_cli, simulated_log, mistake, column,
                                                            reason):
    """The same log written in mm, mN m, degrees or ms: exit 2 naming the column and the
    likely unit mistake, and nothing written."""
    log, _, _ = simulated_log
    rows = [[float(v) for v in line.split(",")] for line in log.read_text().splitlines()[1:]]
    index = {"ms": 0, "mm": 1, "deg": 3, "mNm": 4}[mistake]
    scale = {"ms": 1e3, "mm": 1e3, "deg": 180 / np.pi, "mNm": 1e3}[mistake]
    bad = tmp_path / f"log_{mistake}.csv"
    _write_log(bad, [[v * scale if i == index else v for i, v in enumerate(r)] for r in rows])
    out = tmp_path / "est"
    status, _, err = run_cli("estimate", bad, "--out", out)
    assert status == 2, err
    assert f"column '{column}'" in err and reason in err and err.count("\n") == 1
    assert not out.exists()


def test_estimate_in_a_calibrated_sensor_frame(tmp_path, run_cli, simulated_log):
    """The same log recorded by a camera turned by 0.4 rad and shifted by (30, −20) mm,
    read with the calibration's `setup.toml`: the estimates (base frame) are those of
    the log in the base frame (the filter is equivariant under the rigid frame change
    with an isotropic position noise)."""
    import csv

    log, F_mean, _ = simulated_log
    a, t = 0.4, np.array([0.03, -0.02])
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    rows = list(csv.reader(log.read_text().splitlines()))
    moved = []
    for r in rows[1:]:
        v = np.array(r, dtype=float)
        xy = R.T @ (v[1:3] - t)
        moved.append([r[0], *map(repr, xy.tolist()), repr(float(v[3] - a)), r[4], r[5]])
    _write_log(tmp_path / "camera.csv", moved)
    (tmp_path / "setup.toml").write_text(f"[setup]\ntension_scale = [1.0, 1.0]\nframe_rotation = {R.tolist()}\n"
                                         f"frame_translation_m = {t.tolist()}\n")
    cfg = tmp_path / "est.toml"
    cfg.write_text("[estimate]\naverage = 100\n")
    status, _, err = run_cli("estimate", tmp_path / "camera.csv", "--out", tmp_path / "est", "--filter", "recursive",
                             "--config", cfg, "--setup", tmp_path / "setup.toml")
    assert status == 0, err
    est = np.array([[float(r["Fx"]), float(r["Fy"])] for r in read_csv(tmp_path / "est" / "estimates.csv")])
    np.testing.assert_allclose(est, F_mean, rtol=1e-7, atol=1e-10)
    (tmp_path / "bad.toml").write_text("[setup]\nframe_rotation = [[1.0, 0.5], [0.0, 1.0]]\n")
    status, _, err = run_cli("estimate", tmp_path / "camera.csv", "--out", tmp_path / "est2", "--config", cfg,
                             "--setup", tmp_path / "bad.toml")
    assert status == 2 and "must be a 2x2 rotation" in err


@pytest.mark.slow
def test_estimate_with_uncertain_stiffness_writes_its_estimate(tmp_path, run_cli, simulated_log):
    """`[uncertainty]` and `parameters = "estimate"`: the stiffness is estimated with the
    load and written after it; the log's robot is the nominal one, so its estimated
    change is within 3σ of zero and the force as before near the true 100 mN."""
    log, _, _ = simulated_log
    cfg = tmp_path / "est.toml"
    cfg.write_text("[estimate]\naverage = 100\nfilter = 'recursive'\nparameters = 'estimate'\n\n"
                   "[[uncertainty.parameters]]\nkind = 'stiffness_scale'\nsigma = 0.1\n")
    status, out, err = run_cli("estimate", log, "--out", tmp_path / "est", "--config", cfg)
    assert status == 0, err
    rows = read_csv(tmp_path / "est" / "estimates.csv")
    last = rows[-1]
    d, var = float(last["d_bending_stiffness_scale"]), float(last["var_d_bending_stiffness_scale"])
    assert abs(d) < 3 * var**0.5 and var < 0.1**2
    assert abs(float(last["Fx"]) - 0.1) < 0.03 and "estimated change" in out


def test_static_estimates_recover_known_weights(tmp_path, run_cli):
    """`--static` on a static log of six configurations, five rows each, four of them
    under known tip loads of 10–20 mN: one batch MAP per configuration, each equal to
    `cf.static_load_map` of its rows in Python, and every logged load within 4 of the
    estimate's σ (Mahalanobis); a bad [static] key is named."""
    import csv

    import jax

    import contforce as cf
    from contforce import calibration as cal
    from helpers import PLANAR_CALIBRATION_TAU as TAU

    robot = cf.PlanarTendonRobot()
    sig = np.array([1e-4, 1e-4, np.radians(0.1), 1e-4, 1e-4])
    Q = np.diag(sig**2)
    loads = np.array([[0, 0], [0, 0], [0.02, 0], [0, 0.02], [0.01, -0.01], [-0.02, 0.01]])
    data = cal.simulate_static(cal.Setup(robot), TAU, Q, jax.random.key(4), repeats=5, load=loads)
    with open(tmp_path / "static.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["config", "tau1", "tau2", "x", "y", "theta", "Fx", "Fy"])
        for i in range(data.num_rows):
            c = data.index[i]
            w.writerow([f"pose{c}", *map(repr, data.tensions[i].tolist()), *map(repr, data.outputs[i].tolist()),
                        *map(repr, loads[c].tolist())])
    (tmp_path / "cfg.toml").write_text("[estimate]\nposition_sigma_mm = 0.1\nangle_sigma_deg = 0.1\n"
                                       "tau_sigma_mNm = 0.1\n[static]\nforce_sigma_mN = 200\n")
    status, out, err = run_cli("estimate", tmp_path / "static.csv", "--static", "--config", tmp_path / "cfg.toml",
                               "--out", tmp_path / "est")
    assert status == 0, err
    rows = read_csv(tmp_path / "est" / "static_estimates.csv")
    assert [r["config"] for r in rows] == [f"pose{c}" for c in range(6)] and all(r["rows"] == "5" for r in rows)
    for c, r in enumerate(rows):
        zs = np.concatenate([data.outputs, data.tensions], axis=1)[data.index == c]
        est = cf.static_load_map(robot, zs, Q, P_F0=0.2**2)
        np.testing.assert_allclose([float(r["Fx"]), float(r["Fy"])], est.F, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(float(r["var_Fx"]), est.F_cov[0, 0], rtol=1e-9)
        assert r["ok"] == "1" and float(r["mahalanobis"]) < 4, r
    assert "pose3" in out and "from the logged load" in out
    (tmp_path / "bad.toml").write_text("[static]\nforce_sigma = 200\n")
    status, _, err = run_cli("estimate", tmp_path / "static.csv", "--static", "--config", tmp_path / "bad.toml",
                             "--out", tmp_path / "bad")
    assert status == 2 and "static.force_sigma" in err and not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_static_estimates_pick_the_disc_a_weight_hangs_from(tmp_path, run_cli):
    """A spatial static log (the shape sensor at four points) of two configurations
    with 0.1 N hung from the disc at L/2 (its arc length not in the log): with
    `[static] candidates` at L/2 and L the estimate picks L/2 in both, and equals
    `cf.compare_models` of its rows in Python."""
    import csv

    import jax

    import contforce as cf
    from contforce import calibration as cal

    L = 0.242
    at = (L / 4, L / 2, 3 * L / 4, L)
    robot = cf.SpatialTendonRobot(sensor="shape", sensor_at=at)
    sig = np.r_[[1e-3] * 12, [0.01] * 4]
    Q = np.diag(sig**2)
    tau = np.array([[1.5, 0.0, 0.0, 0.5], [0.0, 1.0, 0.5, 0.0]])
    load = np.array([[0.0, -0.1, 0.0], [0.1, 0.0, 0.0]])
    data = cal.simulate_static(cal.Setup(robot), tau, Q, jax.random.key(3), repeats=4, load=load,
                               load_at=[L / 2, L / 2])
    names = [*robot.actuator_names, *robot.output_space.coordinate_names]
    with open(tmp_path / "static.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["config", *names])
        for i in range(data.num_rows):
            w.writerow([f"c{data.index[i]}", *map(repr, data.tensions[i].tolist()), *map(repr, data.outputs[i].tolist())])
    (tmp_path / "cfg.toml").write_text(
        f'[robot]\nmodel = "spatial"\nsensor = "shape"\nsensor_at = {list(at)}\n'
        "[estimate]\nshape_sigma_mm = 1.0\ntension_sigma_N = 0.01\n"
        f"[static]\ncandidates = [{L / 2}, {L}]\n")
    status, out, err = run_cli("estimate", tmp_path / "static.csv", "--static", "--config", tmp_path / "cfg.toml",
                               "--out", tmp_path / "est")
    assert status == 0, err
    rows = read_csv(tmp_path / "est" / "static_estimates.csv")
    candidates = robot.point_load_candidates([L / 2, L])
    for c, r in enumerate(rows):
        assert float(r["at_m"]) == pytest.approx(L / 2)
        zs = np.concatenate([data.outputs, data.tensions], axis=1)[data.index == c]
        comp = cf.compare_models(candidates, zs, Q, P_F0=0.2**2)
        assert int(comp.best) == 0 and float(r["posterior"]) == pytest.approx(float(comp.posterior[0]), rel=1e-9)
        np.testing.assert_allclose([float(r[k]) for k in ("Fx", "Fy", "Fz")], comp.estimates.F[0], rtol=1e-8,
                                   atol=1e-12)
        d = np.asarray(comp.estimates.F[0]) - load[c]
        assert d @ np.linalg.solve(np.asarray(comp.estimates.F_cov[0]), d) < 16
