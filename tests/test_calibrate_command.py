"""`contforce calibrate`: a static log in, the calibrated robot table and the report
out; a bad log or config refused before any work."""

import csv
import json
import tomllib

import equinox as eqx
import jax
import numpy as np
import pytest

import contforce as cf
from contforce import calibration as cal
from helpers import PLANAR_CALIBRATION_Q as PLANAR_Q, PLANAR_CALIBRATION_TAU as PLANAR_TAU, planar_truth

CONFIG = """
[robot]
youngs_modulus = 210e9

[calibration]
position_sigma_mm = 0.1
angle_sigma_deg = 0.1
tau_sigma_mNm = 0.1

[[calibration.parameters]]
kind = "stiffness_scale"
sigma = 0.3

[[calibration.parameters]]
kind = "tension_scale"
sigma = 0.3

[[calibration.parameters]]
kind = "sensor_frame"
"""


def _write_log(path, data, robot, *, scale=1.0):
    names = [*robot.actuator_names, *robot.output_space.coordinate_names]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["config", *names, *robot.load_names])
        for i in range(data.num_rows):
            c = data.index[i]
            w.writerow([f"c{c}", *(repr(float(v)) for v in data.tensions[i]),
                        *(repr(float(v) * scale) for v in data.outputs[i]),
                        *(repr(float(v)) for v in data.load[c])])


@pytest.mark.xdist_group("docs")  # the calibration guide's example: one compiled program
def test_calibrate_writes_a_robot_table_the_other_commands_read(tmp_path, run_cli):
    robot = cf.PlanarTendonRobot()
    loads = np.array([[0, 0], [0, 0], [0.02, 0], [0, 0.02], [0.01, -0.01], [-0.02, 0.01]])
    data = cal.simulate_static(planar_truth(robot), PLANAR_TAU, PLANAR_Q, jax.random.key(2), repeats=2, load=loads)
    _write_log(tmp_path / "log.csv", data, robot)
    (tmp_path / "cal.toml").write_text(CONFIG)
    status, out, err = run_cli("calibrate", str(tmp_path / "log.csv"), "--config", str(tmp_path / "cal.toml"),
                               "--out", str(tmp_path / "out"))
    assert status == 0, err
    assert "bending_stiffness_scale" in out and "pooled residual" in out
    for name in ("robot.toml", "setup.toml", "parameters.csv", "correlation.csv", "calibration.json",
                 "residuals.csv", "backbones.png", "residuals.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0, name
    table = tomllib.loads((tmp_path / "out" / "robot.toml").read_text())["robot"]
    rows = {r["name"]: r for r in csv.DictReader((tmp_path / "out" / "parameters.csv").read_text().splitlines())}
    scale, sigma = float(rows["bending_stiffness_scale"]["value"]), float(rows["bending_stiffness_scale"]["sigma"])
    assert abs(scale - 1.2) < 4 * sigma
    assert table["youngs_modulus"] == pytest.approx(210e9 * scale, rel=1e-12)
    report = json.loads((tmp_path / "out" / "calibration.json").read_text())
    assert report["result"] == "successful" and report["not_identifiable"] == []
    assert 0.05 < report["rmse_mm"] < 0.15  # the noise is 0.1 mm per coordinate
    # The calibrated table is a robot the other commands build.
    from contforce.apps import build_model, parse_robot

    model = build_model(parse_robot(table))
    assert float(model.bending_stiffness) == pytest.approx(float(robot.bending_stiffness) * scale, rel=1e-9)


def test_bad_logs_and_configs_are_refused_before_any_work(tmp_path, run_cli):
    robot = cf.PlanarTendonRobot()
    data = cal.StaticData([0, 1], [[0.01, 0.0], [0.0, 0.01]], [[0.2, 0.05, 0.3], [0.2, -0.05, -0.3]],
                          load=np.zeros((2, 2)))
    (tmp_path / "cal.toml").write_text(CONFIG)
    args = ("--config", str(tmp_path / "cal.toml"), "--out", str(tmp_path / "out"))
    _write_log(tmp_path / "mm.csv", data, robot, scale=1e3)
    status, _, err = run_cli("calibrate", str(tmp_path / "mm.csv"), *args)
    assert status == 2 and "a log in mm?" in err
    (tmp_path / "short.csv").write_text("config,tau1,x,y,theta\nc,0.01,0.2,0.0,0.0\n")
    status, _, err = run_cli("calibrate", str(tmp_path / "short.csv"), *args)
    assert status == 2 and "missing column(s) 'tau2'" in err
    (tmp_path / "load.csv").write_text("config,tau1,tau2,x,y,theta,Fx,Fy\n"
                                       "a,0.01,0,0.2,0.05,0.3,0,0\na,0.01,0,0.2,0.05,0.3,0.01,0\n")
    status, _, err = run_cli("calibrate", str(tmp_path / "load.csv"), *args)
    assert status == 2 and "line 3: configuration 'a' has another load" in err
    (tmp_path / "bad.toml").write_text(CONFIG.replace('kind = "sensor_frame"', 'kind = "sensor_frame"\nsigma = 1'))
    status, _, err = run_cli("calibrate", str(tmp_path / "load.csv"), "--config", str(tmp_path / "bad.toml"),
                             "--out", str(tmp_path / "out"))
    assert status == 2 and "unknown key 'calibration.parameters[2].sigma'" in err
    (tmp_path / "angle.toml").write_text(CONFIG.replace('kind = "sensor_frame"',
                                                        'kind = "tendon_angle"\ntendon = 1\nsigma_deg = 5'))
    status, _, err = run_cli("calibrate", str(tmp_path / "load.csv"), "--config", str(tmp_path / "angle.toml"),
                             "--out", str(tmp_path / "out"))
    assert status == 2 and "no tendon routing" in err
    (tmp_path / "frame.toml").write_text(CONFIG + '[[calibration.per_configuration]]\nkind = "sensor_frame"\n')
    status, _, err = run_cli("calibrate", str(tmp_path / "load.csv"), "--config", str(tmp_path / "frame.toml"),
                             "--out", str(tmp_path / "out"))
    assert status == 2 and "calibration.per_configuration[0]: the sensor frame is shared" in err
    assert not (tmp_path / "out").exists()


DRIFT = np.array([0.96, 1.04, 0.97, 1.03, 1.0, 0.98])  # each configuration's tension drift


@pytest.mark.slow
def test_a_per_configuration_tension_scale_absorbs_day_to_day_drift(tmp_path, run_cli):
    """Configurations recorded with the tension reaching the tendons drifting by up to
    4 % between them (a rig's friction changing over days), at known loads, the
    tensions read by a load cell at 0.01 mN m: a fit without a per-configuration
    nuisance leaves residuals far above the 0.1 mm noise, one with a tension scale per
    configuration (prior σ 5 %) is at the noise, recovers the stiffness and the shared
    tension scale within their σ and each drift; the command writes nuisance.csv."""
    robot = cf.PlanarTendonRobot()
    loads = np.array([[0, 0], [0, 0], [0.02, 0], [0, 0.02], [0.01, -0.01], [-0.02, 0.01]])
    truth = planar_truth(robot)
    Q = np.diag(np.r_[np.diag(PLANAR_Q)[:3], 1e-10, 1e-10])
    parts = [cal.simulate_static(eqx.tree_at(lambda st: st.tension_scale, truth, truth.tension_scale * DRIFT[c]),
                                 PLANAR_TAU[c:c + 1], Q, jax.random.key(10 + c), repeats=2, load=loads[c:c + 1])
             for c in range(len(DRIFT))]
    data = cal.StaticData(np.concatenate([np.full(2, c) for c in range(len(DRIFT))]),
                          np.concatenate([d.tensions for d in parts]), np.concatenate([d.outputs for d in parts]),
                          load=loads)
    params = [cal.StiffnessScale(0.3), cal.TensionScale(0.3), cal.SensorFrame()]
    plain = cal.calibrate(robot, data, params, Q)
    fit = cal.calibrate(robot, data, params, Q, per_configuration=[cal.TensionScale(0.05)])
    assert bool(plain.ok) and bool(fit.ok)
    assert float(plain.rmse) > 3e-4 and 0.5e-4 < float(fit.rmse) < 1.2e-4  # the noise: 1e-4 m
    values = {n: (v, s) for n, v, s in fit.values()}
    for name, true in (("bending_stiffness_scale", 1.2), ("tension_scale", 0.8)):
        v, sig = values[name]
        assert abs(v - true) < 4 * sig, (name, v, sig)
    # The per-configuration scales, relative to the shared one.
    drift = np.array([[v for _, v, _ in row] for row in fit.nuisance_values()])[:, 0]
    drift_sigma = np.asarray(fit.nuisance_sigma)[:, 0]
    assert np.all(np.abs(np.log(drift / DRIFT)) < 4 * drift_sigma), (drift, drift_sigma)
    # The command, with the nuisance table.
    _write_log(tmp_path / "log.csv", data, robot)
    (tmp_path / "cal.toml").write_text(CONFIG.replace("tau_sigma_mNm = 0.1", "tau_sigma_mNm = 0.01")
                                       + '[[calibration.per_configuration]]\nkind = "tension_scale"\nsigma = 0.05\n')
    status, out, err = run_cli("calibrate", str(tmp_path / "log.csv"), "--config", str(tmp_path / "cal.toml"),
                               "--out", str(tmp_path / "out"))
    assert status == 0, err
    rows = list(csv.DictReader((tmp_path / "out" / "nuisance.csv").read_text().splitlines()))
    assert [r["config"] for r in rows] == [f"c{c}" for c in range(len(DRIFT))]
    np.testing.assert_allclose([float(r["tension_scale"]) for r in rows], drift, rtol=1e-6)
