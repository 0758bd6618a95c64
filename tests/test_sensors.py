"""Sensor-accuracy studies: the bound against NumPy, gradients against finite
differences, the required-accuracy solve against its target, the allocation, and
`contforce sensors` (in-process, through `contforce.apps.cli.main`)."""

import csv
import math
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import contforce as cf
from helpers import PAPER_ROBOT as ROBOT, BentModel, central_difference

pytestmark = pytest.mark.xdist_group("sensors")  # one worker: the tests share compilations

TAU = jnp.array([12e-3, 6e-3])
F = jnp.array([0.01, -0.02])
SIG = jnp.array([1e-4, 1e-4, math.radians(0.1), 1e-4, 1e-4])


def numpy_worst_sigma(J, C, sig):
    A = np.block([[J, C], [np.eye(2), np.zeros((2, 2))]])
    info = A.T @ np.diag(1 / np.asarray(sig) ** 2) @ A
    B = np.linalg.inv(info)[2:, 2:]
    return math.sqrt(np.linalg.eigvalsh(B)[-1]), np.linalg.eigh(B)


def test_worst_sigma_and_directions_match_numpy():
    J, C = (np.asarray(a) for a in ROBOT.jacobians(TAU, F))
    ref, (vals, vecs) = numpy_worst_sigma(J, C, SIG)
    assert float(cf.worst_force_sigma(ROBOT, TAU, F, SIG)) == pytest.approx(ref, rel=1e-9)
    d = cf.sensable_directions(ROBOT, TAU, F, SIG)
    np.testing.assert_allclose(np.asarray(d.sigma), np.sqrt(vals), rtol=1e-9)
    assert abs(float(np.asarray(d.directions)[:, 1] @ vecs[:, 1])) == pytest.approx(1.0, abs=1e-9)
    s = np.linalg.svd(C[:2], compute_uv=False)
    np.testing.assert_allclose(np.asarray(d.compliance_singular_values), s, rtol=1e-12)
    # and the bound is the worst direction of cf.force_crlb
    B = np.asarray(cf.force_crlb(ROBOT, TAU, F, jnp.diag(SIG**2)))
    assert math.sqrt(np.linalg.eigvalsh(B)[-1]) == pytest.approx(ref, rel=1e-9)


def test_sensitivities_match_finite_differences():
    sens = cf.bound_sensitivities(ROBOT, TAU, F, SIG)
    fd = central_difference(lambda s: cf.worst_force_sigma(ROBOT, TAU, F, jnp.asarray(s)), SIG, 1e-6 * np.asarray(SIG))
    np.testing.assert_allclose(np.asarray(sens.gradient), fd, rtol=1e-5)
    assert float(jnp.sum(sens.elasticity)) == pytest.approx(1.0, abs=1e-9)  # homogeneous of degree 1


def test_bound_gradients_in_tau_force_and_robot_parameters():
    def g(tau, F, E):
        robot = cf.PlanarTendonRobot(youngs_modulus=E)
        return cf.worst_force_sigma(robot, tau, F, SIG)

    # One compiled program gives the gradient and the values the differences need.
    value_and_grad = jax.jit(jax.value_and_grad(g, argnums=(0, 1, 2)))
    E = jnp.asarray(210e9)
    _, grads = value_and_grad(TAU, F, E)
    hs = (1e-7, 1e-7, 1e3)
    for k, (arg, h) in enumerate(zip((TAU, F, E), hs)):
        arg = jnp.atleast_1d(arg)
        for i in range(arg.shape[0]):
            args = [TAU, F, E]
            up, dn = arg.at[i].add(h), arg.at[i].add(-h)
            args_up, args_dn = list(args), list(args)
            args_up[k] = up if k < 2 else up[0]
            args_dn[k] = dn if k < 2 else dn[0]
            fd = (float(value_and_grad(*args_up)[0]) - float(value_and_grad(*args_dn)[0])) / (2 * h)
            ad = float(jnp.atleast_1d(grads[k])[i])
            assert ad == pytest.approx(fd, rel=2e-4, abs=1e-12 * abs(fd) + 1e-14)


def test_required_accuracy_meets_the_target():
    target = 2e-3
    r = cf.required_pose_scale(ROBOT, TAU, F, SIG, target)
    assert bool(r.feasible) and r.result == optx.RESULTS.successful
    k = float(r.scale)
    assert 0 < k < 1  # the given sensor is not good enough for 2 mN
    got = float(cf.worst_force_sigma(ROBOT, TAU, F, SIG.at[:3].multiply(k)))
    assert got == pytest.approx(target, rel=1e-9)
    assert float(cf.worst_force_sigma(ROBOT, TAU, F, SIG.at[:3].multiply(1.01 * k))) > target
    # a target below what the actuator noise allows is reported infeasible
    impossible = cf.required_pose_scale(ROBOT, TAU, F, SIG, 0.5 * float(r.limit))
    assert not bool(impossible.feasible) and float(impossible.scale) == 0.0


def test_bound_map_and_required_map_agree_with_single_calls():
    grid = cf.workspace_grid(jnp.array([-10e-3, 0.0, 8e-3]), jnp.array([-4e-3, 0.0, 5e-3]))
    bm = cf.bound_map(ROBOT, grid, F * 0, SIG)
    for j in (0, 5, 8):
        ref = float(cf.worst_force_sigma(ROBOT, grid[j], F * 0, SIG))
        assert float(bm.worst_sigma[j]) == pytest.approx(ref, rel=1e-9)
    assert np.isinf(float(bm.worst_sigma[4]))  # the straight robot cannot sense an axial force
    rm = cf.required_pose_scale_map(bm, SIG, 1e-3)
    for j in np.nonzero(np.asarray(rm.feasible) & np.isfinite(np.asarray(rm.scale)))[0]:
        got = float(cf.worst_force_sigma(ROBOT, grid[j], F * 0, SIG.at[:3].multiply(float(rm.scale[j]))))
        assert got == pytest.approx(1e-3, rel=1e-8)


def test_allocation_keeps_the_budget_and_beats_every_nearby_split():
    taus = jnp.array([[12e-3, 6e-3], [-6e-3, -3e-3]])
    bm = cf.bound_map(ROBOT, taus, F * 0, SIG)
    w = SIG**2  # every sensor costs 1 at its given σ
    a = cf.allocate_budget(bm.J, bm.C, SIG, w)
    assert a.result == optx.RESULTS.successful
    assert float(cf.sensor_cost(a.sigmas, w)) == pytest.approx(float(cf.sensor_cost(SIG, w)), rel=1e-10)
    assert float(a.objective) < float(a.baseline)

    def mean_worst(sig):
        return np.mean([float(cf.worst_force_sigma_from_jacobians(J, C, sig)) for J, C in zip(bm.J, bm.C)])

    assert float(a.objective) == pytest.approx(mean_worst(a.sigmas), rel=1e-10)
    rng = np.random.default_rng(0)
    share = np.asarray(a.share)
    for _ in range(10):  # any other split of the same budget is no better
        other = np.clip(share * np.exp(0.05 * rng.standard_normal(5)), 1e-300, None)
        other /= other.sum()
        budget = float(cf.sensor_cost(SIG, w))
        sig = jnp.sqrt(w / (budget * jnp.asarray(other)))
        assert mean_worst(sig) >= float(a.objective) * (1 - 1e-9)


_BENT = np.random.default_rng(0)
BENT = BentModel(jnp.asarray(_BENT.normal(0, 20, (3, 2))), jnp.asarray(_BENT.normal(0, 8, (3, 2))))


@pytest.mark.parametrize("model", [
    pytest.param(BENT, id="small-model"),
    pytest.param(ROBOT, id="robot", marks=pytest.mark.slow),  # through the rod's solve too
])
def test_monte_carlo_rmse_gradient_matches_finite_differences(model):
    """d(RMSE)/dσ through the filter (and, on the robot, the solver), common random
    numbers. One compiled forward-mode pass gives both the value (for the finite
    differences) and the directional derivative (the columns that jax.jacfwd
    batches)."""
    scenario = cf.paper_test2(num_steps=12)
    sig = jnp.array([1e-3, 1e-3, math.radians(1.0), 1e-3, 1e-3])
    make = lambda Q: cf.PaperEKF(Q, jnp.eye(2) * 1e-4)
    rmse = lambda s: cf.monte_carlo_rmse(model, scenario, make, s, num_trials=8, num_average=100)
    jvp = jax.jit(lambda s, v: jax.jvp(rmse, (s,), (v,)))
    for i in range(5):
        e = jnp.zeros(5).at[i].set(1.0)
        _, grad_i = jvp(sig, e)
        h = 1e-4 * float(sig[i])
        fd = (float(jvp(sig + h * e, e)[0]) - float(jvp(sig - h * e, e)[0])) / (2 * h)
        assert float(grad_i) == pytest.approx(fd, rel=1e-4)


def nuisance_bound(J, C, J_u, sig, N, prior, free):
    """NumPy: the load's bound from N measurements of one configuration (each its own
    unknown τ) with the parameter columns `free` unknown under their prior σ."""
    n, d = J.shape[1], C.shape[1]
    J_u = J_u[:, free]
    A = np.block([[J, C, J_u], [np.eye(n), np.zeros((n, d + J_u.shape[1]))]])
    info = A.T @ np.diag(1 / np.asarray(sig) ** 2) @ A
    I = N * (info[n:, n:] - info[n:, :n] @ np.linalg.solve(info[:n, :n], info[:n, n:]))
    I[d:, d:] += np.diag(1 / np.asarray(prior)[free] ** 2)
    return np.linalg.inv(I)[:d, :d]


def test_sensors_command_writes_the_study(tmp_path, run_cli):
    """The study, with the bound when the stiffness and the tension scale are unknown
    (`[uncertainty]`, nuisance.csv) against the joint information in NumPy, J, C, the
    parameter columns and the prior-σ gradient by central differences."""
    cfg = tmp_path / "s.toml"
    cfg.write_text("[sensors]\nmc_trials = 0\ngrid_points = 7\ntarget_force_sigma_mN = 5.0\n"
                   '[[uncertainty.parameters]]\nkind = "stiffness_scale"\nsigma = 0.2\n'
                   '[[uncertainty.parameters]]\nkind = "tension_scale"\nsigma = 0.05\n')
    out = tmp_path / "study"
    status, stdout, err = run_cli("sensors", cfg, "--out", out)
    assert status == 0, err
    with open(out / "nuisance.csv") as f:
        nuisance = list(csv.DictReader(f))
    with open(out / "sensitivities.csv") as f:
        to_si = {"mm": 1e-3, "deg": math.pi / 180, "mNm": 1e-3}
        sig = np.array([float(r["sigma"]) * to_si[r["unit"]] for r in csv.DictReader(f)])
    robot, tau, load = cf.PlanarTendonRobot(), jnp.array([12e-3, 6e-3]), jnp.zeros(2)
    # J, C and the parameter columns, all by central differences of the tip pose
    pose = lambda r, t, f: np.asarray(r.tip_pose(jnp.asarray(t), jnp.asarray(f)))  # noqa: E731
    J = central_difference(lambda t: pose(robot, t, load), np.asarray(tau), 1e-7)
    C = central_difference(lambda f: pose(robot, tau, f), np.zeros(2), 1e-6)
    h = 1e-5
    stiff = lambda e: pose(eqx.tree_at(lambda r: r.bending_stiffness, robot,  # noqa: E731
                                       robot.bending_stiffness * math.exp(e)), tau, load)
    tense = lambda e: pose(robot, tau * math.exp(e), load)  # noqa: E731
    J_u = np.stack([(stiff(h) - stiff(-h)) / (2 * h), (tense(h) - tense(-h)) / (2 * h)], axis=1)
    prior = np.array([0.2, 0.05])
    worst = lambda B: math.sqrt(np.linalg.eigvalsh(B)[-1]) * 1e3  # noqa: E731
    rms = lambda p: math.sqrt(np.trace(nuisance_bound(J, C, J_u, sig, 100, p, [0, 1]))) * 1e3  # noqa: E731
    rows = {(r["parameter"], r["coordinate"]): r for r in nuisance}
    expect = {("known", ""): [], ("all unknown", ""): [0, 1], ("bending_stiffness_scale", "bending_stiffness_scale"): [0],
              ("tension_scale", "tension_scale"): [1]}
    assert list(rows) == list(expect)
    for key, free in expect.items():
        B = nuisance_bound(J, C, J_u, sig, 100, prior, free)
        assert float(rows[key]["worst_force_sigma_mN"]) == pytest.approx(worst(B), rel=1e-6), key
    for k, key in enumerate(list(expect)[2:]):
        step = np.where(np.arange(2) == k, 1e-6, 0.0)
        fd = (rms(prior + step) - rms(prior - step)) / 2e-6
        assert float(rows[key]["d_rms_mN_per_prior_sigma"]) == pytest.approx(fd, rel=1e-4), key
    assert float(rows["all unknown", ""]["worst_force_sigma_mN"]) > 1.05 * float(rows["known", ""]["worst_force_sigma_mN"])
    assert "with the [uncertainty] parameters unknown" in stdout
    with open(out / "sensitivities.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["sensor"] for r in rows] == ["x", "y", "theta", "tau1", "tau2"]
    assert sum(float(r["bound_elasticity"]) for r in rows) == pytest.approx(1.0, abs=1e-9)
    with open(out / "bound_map.csv") as f:
        grid = list(csv.DictReader(f))
    assert len(grid) == 49
    for name in ("bound_map.png", "sensitivities.png", "directions.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    assert "allocation.csv" in os.listdir(out) and "required" not in err
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors]\ntarget_force_sigma_mN = -5\n")
    status, _, err = run_cli("sensors", bad, "--out", tmp_path / "o")
    assert status == 2 and "target_force_sigma_mN" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_sensors_command_studies_the_spatial_robot(tmp_path, run_cli):
    """`contforce sensors` on `[robot] model = "spatial"`: one row per measured
    component (the tip pose's position and rotation vector, the four tensions), the
    worst-direction σ at the configuration against the joint-information inverse in
    NumPy from the robot's own J and C, the workspace map over the two chosen
    tendons with the others held, and the spatial-only validation."""
    cfg = tmp_path / "s.toml"
    cfg.write_text('[robot]\nmodel = "spatial"\n[sensors]\nmc_trials = 0\ngrid_points = 2\nmeasurements = 1\n'
                   "tension_N = [1.0, 0.3, 0.2, 0.3]\ngrid_actuators = [1, 3]\ngrid_tension1_N = [0.5, 1.0]\n"
                   "grid_tension2_N = [0.2, 0.6]\nallocation_tension_N = [[1.0, 0.3, 0.2, 0.3]]\n")
    out = tmp_path / "study"
    status, stdout, err = run_cli("sensors", cfg, "--out", out)
    assert status == 0, err
    with open(out / "sensitivities.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["sensor"] for r in rows] == ["x", "y", "z", "phi_x", "phi_y", "phi_z", "T1", "T2", "T3", "T4"]
    assert [r["unit"] for r in rows] == ["mm"] * 3 + ["deg"] * 3 + ["N"] * 4
    assert sum(float(r["bound_elasticity"]) for r in rows) == pytest.approx(1.0, abs=1e-9)
    robot = cf.SpatialTendonRobot()
    tau = jnp.array([1.0, 0.3, 0.2, 0.3])
    # J and C from the wrench's program, which tests/test_spatial.py compiles too (one
    # compilation for both files); C is its force columns, the robot's estimated load
    J, C = (np.asarray(a) for a in robot.jacobians(tau, jnp.zeros(3), jnp.zeros(3), load="wrench"))
    C = C[:, :robot.load_dim]
    sig = np.r_[[1e-3] * 3, [math.radians(1.0)] * 3, [0.125] * 4]
    A = np.block([[J, C], [np.eye(4), np.zeros((4, 3))]])
    B = np.linalg.inv(A.T @ np.diag(1 / sig**2) @ A)[4:, 4:]
    vals = np.linalg.eigvalsh(B)
    with open(out / "directions.csv") as f:
        dirs = {r["kind"]: r for r in csv.DictReader(f)}
    assert list(dirs) == ["bound_best", "bound_2", "bound_worst", "compliance_max", "compliance_2", "compliance_min"]
    assert float(dirs["bound_worst"]["sigma_or_singular_value"]) == pytest.approx(math.sqrt(vals[-1]) * 1e3, rel=1e-7)
    assert float(dirs["bound_best"]["sigma_or_singular_value"]) == pytest.approx(math.sqrt(vals[0]) * 1e3, rel=1e-7)
    assert f"{math.sqrt(vals[-1]) * 1e3:.2f} mN" in stdout
    with open(out / "bound_map.csv") as f:
        grid = list(csv.DictReader(f))
    assert [(float(r["T1_N"]), float(r["T3_N"])) for r in grid] == [(0.5, 0.2), (1.0, 0.2), (0.5, 0.6), (1.0, 0.6)]
    assert {"worst_direction_Fz", "required_position_sigma_mm", "required_orientation_sigma_deg"} <= set(grid[0])
    for name in ("bound_map.png", "sensitivities.png", "directions.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    for text, key in [('[robot]\nmodel = "spatial"\nload = "wrench"\n', "robot.load"),
                      ('[robot]\nmodel = "spatial"\n[sensors]\ngrid_actuators = [1, 5]\n', "sensors.grid_actuators"),
                      ('[robot]\nmodel = "spatial"\n[sensors]\ntau_mNm = [1.0, 2.0]\n', "tau_mNm"),
                      ('[robot]\nmodel = "spatial"\n[sensors]\nmc_scenario = "test2"\n', "sensors.mc_scenario")]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        status, _, err = run_cli("sensors", bad, "--out", tmp_path / "o")
        assert status == 2 and key in err and err.count("\n") == 1, err
        assert not (tmp_path / "o").exists()
