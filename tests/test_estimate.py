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
