"""Calibration (`cf.calibration`): the exact Gaussian posterior of a linear model, what
the data cannot separate, and the spatial robot's stiffness, tendon angle and sensor
frame recovered from simulated static data."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import contforce as cf
from contforce import calibration as cal
from helpers import PLANAR_CALIBRATION_Q, PLANAR_CALIBRATION_TAU, planar_truth, rot2 as _rot2


def _linear_problem():
    rng = np.random.default_rng(3)
    model = cf.LinearForceModel(jnp.asarray(rng.normal(size=6) * 0.01), jnp.asarray(rng.normal(size=(6, 2)) * 0.01),
                                jnp.asarray(rng.normal(size=(6, 3)) * 0.1))
    C, reps = 5, 2
    index = np.repeat(np.arange(C), reps)
    tau = rng.uniform(0.5, 2.0, size=(C, 2))
    loads = np.zeros((C, 3))
    loads[3:] = rng.normal(size=(2, 3)) * 0.05  # two configurations carry a known load
    sig_p, sig_t = 1e-3, 0.01
    Q = np.diag([sig_p**2] * 6 + [sig_t**2] * 2)
    true = cal.Setup(eqx_tree_at(model, p0=model.p0 + 0.002, C=model.C * 1.1))
    data = cal.simulate_static(true, tau, Q, jax.random.key(0), repeats=reps, load=loads)
    assert data.num_rows == C * reps and np.allclose(data.index, index)
    return model, data, Q, loads, (sig_p, sig_t)


def eqx_tree_at(model, **fields):
    import equinox as eqx

    return eqx.tree_at(lambda m: tuple(getattr(m, k) for k in fields), model, tuple(fields.values()))


def test_linear_calibration_is_the_exact_gaussian_posterior():
    """A model linear in its parameters and actuation: the MAP, its covariance and the
    data's information are those of the Gaussian posterior, written out with NumPy."""
    model, data, Q, loads, (sig_p, sig_t) = _linear_problem()
    s0, s1 = 0.005, 0.2
    params = [cal.Offset(lambda m: m.p0, [s0] * 6, name="p0"), cal.Offset(lambda m: m.C, [s1] * 18, name="C")]
    fit = cal.calibrate(model, data, params, Q)
    assert bool(fit.ok)
    # x = [u_p0 (6), u_C (18, row-major), τ_c (C × 2)]: z_out = p0 + u_p0 + J τ + (C + u_C) F.
    C, n = data.num_configs, 2
    p = 6 + 18
    rows, rhs, w = [], [], []
    J = np.asarray(model.J)
    for i in range(data.num_rows):
        c = data.index[i]
        A = np.zeros((6, p + C * n))
        A[:, :6] = np.eye(6)
        A[:, 6:p] = np.kron(np.eye(6), loads[c])
        A[:, p + c * n:p + (c + 1) * n] = J
        rows.append(A)
        rhs.append(data.outputs[i] - np.asarray(model.p0) - np.asarray(model.C) @ loads[c])
        w.append(np.full(6, 1 / sig_p))
        A = np.zeros((n, p + C * n))
        A[:, p + c * n:p + (c + 1) * n] = np.eye(n)
        rows.append(A)
        rhs.append(data.tensions[i])
        w.append(np.full(n, 1 / sig_t))
    prior = np.zeros((p, p + C * n))
    prior[:, :p] = np.eye(p)
    A = np.concatenate(rows + [prior]) * np.concatenate(w + [np.array([1 / s0] * 6 + [1 / s1] * 18)])[:, None]
    b = np.concatenate(rhs + [np.zeros(p)]) * np.concatenate(w + [np.array([1 / s0] * 6 + [1 / s1] * 18)])
    cov = np.linalg.inv(A.T @ A)
    x = cov @ A.T @ b
    np.testing.assert_allclose(fit.u, x[:p], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(fit.actuation, x[p:].reshape(C, n), rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(fit.u_cov, cov[:p, :p], rtol=1e-7, atol=1e-16)
    # The data's information on u (τ marginalised), prior-whitened.
    Ad = A[:-p]
    I = Ad.T @ Ad
    F = I[:p, :p] - I[:p, p:] @ np.linalg.solve(I[p:, p:], I[p:, :p])
    S = np.array([s0] * 6 + [s1] * 18)
    np.testing.assert_allclose(fit.information, np.linalg.eigvalsh(S[:, None] * F * S[None]), rtol=1e-6, atol=1e-6)
    # Two loaded configurations show C along two load directions per row: the third is
    # unseen, six directions (one per output row) reported as not identifiable.
    assert int(np.sum(~np.asarray(fit.identifiable))) == 6
    unseen = fit.unidentifiable()
    assert all(set(d) <= {f"C{k}" for k in range(1, 19)} for d in unseen)
    # The pooled residual is the noise's.
    assert 0.7 < float(fit.rmse) / sig_p < 1.1


def test_a_per_configuration_nuisance_is_the_exact_gaussian_posterior():
    """An offset of the output per configuration (`per_configuration`, its own prior,
    each configuration its own coordinates) beside the shared offset: MAP, the shared
    parameters' covariance (the nuisance marginalised), each configuration's nuisance
    and σ, and the data's information are the Gaussian posterior's, in NumPy."""
    model, data, Q, loads, (sig_p, sig_t) = _linear_problem()
    s0, s_w = 0.005, 0.001
    shared = [cal.Offset(lambda m: m.p0, [s0] * 6, name="p0")]
    per = [cal.Offset(lambda m: m.p0, [s_w] * 6, name="day")]
    fit = cal.calibrate(model, data, shared, Q, per_configuration=per)
    assert bool(fit.ok) and fit.nuisance.shape == (data.num_configs, 6)
    assert fit.nuisance_names == tuple(f"day{k}" for k in range(1, 7))
    # x = [u (6), τ_c (C × 2), w_c (C × 6)]: z_out = p0 + u + w_c + J τ_c + C F_c.
    C, n, p = data.num_configs, 2, 6
    cols = p + C * n + C * p
    rows, rhs, w = [], [], []
    for i in range(data.num_rows):
        c = data.index[i]
        A = np.zeros((6, cols))
        A[:, :p] = np.eye(6)
        A[:, p + c * n:p + (c + 1) * n] = np.asarray(model.J)
        A[:, p + C * n + c * p:p + C * n + (c + 1) * p] = np.eye(6)
        rows.append(A)
        rhs.append(data.outputs[i] - np.asarray(model.p0) - np.asarray(model.C) @ loads[c])
        w.append(np.full(6, 1 / sig_p))
        A = np.zeros((n, cols))
        A[:, p + c * n:p + (c + 1) * n] = np.eye(n)
        rows.append(A)
        rhs.append(data.tensions[i])
        w.append(np.full(n, 1 / sig_t))
    prior = np.zeros((p + C * p, cols))
    prior[:p, :p] = np.eye(p)
    prior[p:, p + C * n:] = np.eye(C * p)
    weights = np.concatenate(w + [np.array([1 / s0] * p + [1 / s_w] * (C * p))])
    A = np.concatenate(rows + [prior]) * weights[:, None]
    b = np.concatenate(rhs + [np.zeros(p + C * p)]) * weights
    cov = np.linalg.inv(A.T @ A)
    x = cov @ A.T @ b
    np.testing.assert_allclose(fit.u, x[:p], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(fit.u_cov, cov[:p, :p], rtol=1e-7, atol=1e-16)
    np.testing.assert_allclose(fit.actuation, x[p:p + C * n].reshape(C, n), rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(fit.nuisance, x[p + C * n:].reshape(C, p), rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(fit.nuisance_sigma, np.sqrt(np.diag(cov)[p + C * n:]).reshape(C, p), rtol=1e-7)
    # The data's information on u, τ and the nuisance (with its prior) marginalised.
    D = np.concatenate(rows + [prior[p:]]) * np.concatenate(w + [np.array([1 / s_w] * (C * p))])[:, None]
    I = D.T @ D
    F = I[:p, :p] - I[:p, p:] @ np.linalg.solve(I[p:, p:], I[p:, :p])
    np.testing.assert_allclose(fit.information, np.linalg.eigvalsh(s0**2 * F), rtol=1e-6, atol=1e-6)
    with pytest.raises(TypeError, match="per_configuration"):
        cal.calibrate(model, data, shared, Q, per_configuration=[cal.SensorFrame()])


@pytest.mark.xdist_group("docs")  # the calibration guide's example: one compiled program
def test_planar_stiffness_and_tension_scale_enter_as_their_ratio():
    """Unloaded tip poses see only τ/EI: with both scales free the direction log s_T =
    log s_E is flagged and its split is the prior's, while their ratio is recovered; a
    known tip load separates them. The planar sensor frame is recovered too."""
    robot = cf.PlanarTendonRobot()
    Q, tau, true = PLANAR_CALIBRATION_Q, PLANAR_CALIBRATION_TAU, planar_truth(robot)
    params = [cal.StiffnessScale(0.3), cal.TensionScale(0.3), cal.SensorFrame()]
    unloaded = cal.simulate_static(true, tau, Q, jax.random.key(1), repeats=2)
    fit = cal.calibrate(robot, unloaded, params, Q)
    assert bool(fit.ok)
    [direction] = fit.unidentifiable()
    assert set(direction) == {"bending_stiffness_scale", "tension_scale"}
    assert abs(direction["bending_stiffness_scale"] - direction["tension_scale"]) < 1e-3
    u, cov = np.asarray(fit.u), np.asarray(fit.u_cov)
    ratio = u[1] - u[0]
    assert abs(ratio - math.log(0.8 / 1.2)) < 4 * math.sqrt(cov[0, 0] + cov[1, 1] - 2 * cov[0, 1])
    # The split is the prior's: the posterior σ of the sum stays near the prior's √2 σ.
    assert math.sqrt(cov[0, 0] + cov[1, 1] + 2 * cov[0, 1]) > 0.9 * 0.3 * math.sqrt(2)
    truth = np.array([0.3, 0.01, -0.02])
    assert np.all(np.abs(u[2:] - truth) < 4 * np.sqrt(np.diag(cov)[2:]))
    # A known tip load (10 and 20 mN) tells the stiffness from the tension scale.
    loads = np.array([[0, 0], [0, 0], [0.02, 0], [0, 0.02], [0.01, -0.01], [-0.02, 0.01]])
    loaded = cal.simulate_static(true, tau, Q, jax.random.key(2), repeats=2, load=loads)
    fit = cal.calibrate(robot, loaded, params, Q)
    assert bool(fit.ok) and bool(np.all(fit.identifiable))
    z = (np.asarray(fit.u) - np.array([math.log(1.2), math.log(0.8), *truth])) / np.asarray(fit.sigma)
    assert np.all(np.abs(z) < 4), z


@pytest.mark.slow
def test_spatial_calibration_recovers_stiffness_tendon_angle_precurvature_and_frame():
    """The default spatial robot seen by a camera in a rotated, shifted frame: E off by
    50 %, tendon 1 turned by 20°, a residual curvature of (0.8, −0.5) 1/m, the frame
    unknown (started from the data), nine unloaded configurations of four backbone
    points at 1 mm: every parameter within 4σ and the pooled residual within 15 % of
    the noise. (Four points, not eleven, to compile fewer pieces of the rod;
    `benchmarks/calibration.py` runs eleven.)"""
    L = 0.242
    robot = cf.SpatialTendonRobot(sensor="shape", sensor_at=(L / 4, L / 2, 3 * L / 4, L))
    params = [cal.StiffnessScale(0.5), cal.TendonAngle(0, math.radians(30)), cal.Precurvature(2.0),
              cal.SensorFrame()]
    truth = np.array([math.log(1.5), math.radians(20), 0.8, -0.5, 0.1, -0.2, 0.3, 0.05, -0.02, 0.1])
    true = cal.setup_at(cal.Setup(robot), params, truth)
    np.testing.assert_allclose(true.model.precurvature, [0.8, -0.5, 0.0])
    tau = np.array([[0, 0, 0, 0], [2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 2], [1.5, 1, 0, 0],
                    [0, 1, 1.5, 0], [0, 0, 1, 1.5], [1, 0, 0, 1.5]], float)
    Q = np.diag([1e-6] * 12 + [1e-4] * 4)
    data = cal.simulate_static(true, tau, Q, jax.random.key(0))
    fit = cal.calibrate(robot, data, params, Q)
    assert bool(fit.ok) and bool(np.all(fit.identifiable))
    z = (np.asarray(fit.u) - truth) / np.asarray(fit.sigma)
    assert np.all(np.abs(z) < 4), z
    assert abs(float(fit.rmse) / 1e-3 - 1) < 0.15
    names = [n for n, _, _ in fit.values()]
    assert names[:4] == ["bending_stiffness_scale", "tendon1_angle", "precurvature_x", "precurvature_y"]
    assert abs(fit.values()[0][1] - 1.5) < 4 * fit.values()[0][2]


@pytest.mark.slow
def test_a_pulleys_transmission_is_recovered_from_known_weights():
    """Known loads logged as m g along the pulley's direction, of which 85 % reaches
    the robot: with the stiffness known, the load transmission, the tension scale and
    the frame are recovered within 4σ with a χ² inside its 99 % range; a fit that
    assumes full transmission is far outside it (the tensions' residuals absorb part
    of the missing load, so its point residual alone hardly shows it)."""
    import equinox as eqx

    robot = cf.PlanarTendonRobot()
    Q, tau = PLANAR_CALIBRATION_Q, PLANAR_CALIBRATION_TAU
    truth = eqx.tree_at(lambda st: (st.model, st.load_transmission), planar_truth(robot),
                        (robot, jnp.asarray(0.85)))
    loads = np.array([[0, 0], [0.03, 0], [0, 0.03], [0.02, 0.02], [0.03, -0.01], [-0.02, 0.03]])
    data = cal.simulate_static(truth, tau, Q, jax.random.key(5), repeats=2, load=loads)
    params = [cal.TensionScale(0.3), cal.LoadTransmission(0.3), cal.SensorFrame()]
    fit = cal.calibrate(robot, data, params, Q)
    assert bool(fit.ok) and bool(np.all(fit.identifiable))
    z = (np.asarray(fit.u) - np.array([math.log(0.8), math.log(0.85), 0.3, 0.01, -0.02])) / np.asarray(fit.sigma)
    assert np.all(np.abs(z) < 4), z
    from scipy.stats import chi2

    dof = data.num_rows * 5 - 5 - data.num_configs * 2  # residuals − unknowns (u, each τ_c)
    assert chi2.ppf(0.005, dof) < float(fit.chi2) < chi2.ppf(0.995, dof) and float(fit.rmse) < 1.2e-4
    full = cal.calibrate(robot, data, [params[0], params[2]], Q)
    assert float(full.chi2) > 2 * chi2.ppf(0.995, dof + 1), float(full.chi2)


def test_kabsch_recovers_a_rotation_and_translation():
    rng = np.random.default_rng(0)
    R = np.asarray(jax.numpy.asarray(cf.SO3().retract(jnp.array([1.0, 0, 0, 0]), jnp.array([0.3, -0.5, 1.0]))))
    import jaxlie

    with cf.core.standard_promotion():
        R = np.asarray(jaxlie.SO3(jnp.asarray(R)).as_matrix())
    t = np.array([0.1, -0.2, 0.3])
    src = rng.normal(size=(10, 3))
    R_fit, t_fit = cal.kabsch(src, src @ R.T + t)
    np.testing.assert_allclose(R_fit, R, atol=1e-12)
    np.testing.assert_allclose(t_fit, t, atol=1e-12)
    assert cal.kabsch(src[:2], src[:2]) is None  # two points do not fix a rotation


def test_bad_calibration_input_is_named():
    robot = cf.PlanarTendonRobot()
    Q = np.diag([1e-6, 1e-6, 1e-4, 1e-6, 1e-6])
    data = cal.StaticData([0, 0, 1], np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="at least one parameter"):
        cal.calibrate(robot, data, [], Q)
    with pytest.raises(ValueError, match="given twice"):
        cal.calibrate(robot, data, [cal.StiffnessScale(0.1), cal.StiffnessScale(0.2)], Q)
    with pytest.raises(ValueError, match="no tendon routing"):
        cal.calibrate(robot, data, [cal.TendonAngle(0, 0.1)], Q)
    with pytest.raises(ValueError, match="PlanarTendonRobot has no precurvature"):
        cal.calibrate(robot, data, [cal.Precurvature(1.0)], Q)
    with pytest.raises(ValueError, match="per-configuration parameter is given twice"):
        cal.calibrate(robot, data, [cal.StiffnessScale(0.1)], Q,
                      per_configuration=[cal.TensionScale(0.1), cal.TensionScale(0.2)])
    with pytest.raises(ValueError, match="3 tensions per row, the model has 2"):
        cal.calibrate(robot, cal.StaticData([0], np.zeros((1, 3)), np.zeros((1, 3))), [cal.StiffnessScale(0.1)], Q)
    with pytest.raises(ValueError, match="positive definite"):
        cal.calibrate(robot, data, [cal.StiffnessScale(0.1)], -Q)
    with pytest.raises(ValueError, match="sigma must be positive"):
        cal.StiffnessScale(-0.1)
    with pytest.raises(ValueError, match="row 1 measures nothing"):
        cal.StaticData([0, 1], np.zeros((2, 2)), [[0, 0, 0], [np.nan] * 3])
    with pytest.raises(ValueError, match="load_at needs a model with point loads"):
        cal.calibrate(robot, cal.StaticData([0], np.zeros((1, 2)), np.zeros((1, 3)), load_at=[0.1]),
                      [cal.StiffnessScale(0.1)], Q)
    spatial = cf.SpatialTendonRobot()
    with pytest.raises(ValueError, match="part of an orientation"):
        z = np.zeros((1, 7))
        z[0, 3] = np.nan
        cal.calibrate(spatial, cal.StaticData([0], np.zeros((1, 4)), z), [cal.StiffnessScale(0.1)], np.eye(10))


def test_parameter_jacobian_matches_central_differences():
    """∂h/∂u of the planar robot's tip pose in a rotated, shifted camera frame, with a
    stiffness scale, a tension scale and the frame as parameters: the exact
    forward-mode Jacobian against central differences of the output."""
    from helpers import central_difference

    robot = cf.PlanarTendonRobot()
    params = [cal.StiffnessScale(0.3), cal.TensionScale(0.3, tendon=1), cal.SensorFrame()]
    setup = cal.Setup(robot, frame_rotation=_rot2(0.4), frame_translation=[0.02, 0.01])
    u = np.array([0.1, -0.2, 0.05, 0.003, -0.004])
    tau, F = np.array([8e-3, -4e-3]), np.array([0.02, -0.01])
    lin = cal.linearize_parameters(setup, params, tau, F, u)
    assert bool(lin.result == cf.RESULTS.successful)

    def h(v):
        s = cal.setup_at(setup, params, jnp.asarray(v))
        value = s.to_sensor(s.model.predict(s.tension_scale * tau, F).value)
        return np.asarray(robot.output_space.residual(value, lin.value))

    np.testing.assert_allclose(lin.J_u, central_difference(h, u, 1e-6), rtol=1e-6, atol=1e-9)


def test_force_bound_with_unknown_parameters_is_the_joint_information_bound():
    """A linear model whose offset p0 is uncertain: the bound on F with u unknown is the
    load block of the inverse of the whole problem's Bayesian information (every
    configuration's τ, F and u together), written out with NumPy; with u known it is
    `cf.force_crlb`'s; σ's gradient against central differences."""
    from helpers import central_difference

    model, _, Q, _, _ = _linear_problem()
    s0 = np.array([1e-3, 2e-3, 3e-3, 1e-3, 2e-3, 3e-3])
    params = [cal.Offset(lambda m: m.p0, s0, name="p0")]
    setup = cal.Setup(model)
    taus = np.array([[1.0, 0.5], [0.2, 1.5], [1.2, 1.1]])
    F = np.array([0.01, -0.02, 0.03])
    B = cal.force_crlb(setup, params, taus, F, Q)
    assert bool(B.result == cf.RESULTS.successful)
    T, n, d, p = 3, 2, 3, 6
    J, C = np.asarray(model.J), np.asarray(model.C)
    rows = []
    for t in range(T):
        top = np.zeros((6, T * n + d + p))
        top[:, t * n:(t + 1) * n], top[:, T * n:T * n + d], top[:, T * n + d:] = J, C, np.eye(6)
        bottom = np.zeros((n, T * n + d + p))
        bottom[:, t * n:(t + 1) * n] = np.eye(n)
        rows.append(np.concatenate([top, bottom]))
    W = np.linalg.inv(Q)
    info = sum(A.T @ W @ A for A in rows)
    prior = np.zeros_like(info)
    prior[T * n + d:, T * n + d:] = np.diag(1 / s0**2)
    joint = np.linalg.inv(info + prior)[T * n:T * n + d, T * n:T * n + d]
    np.testing.assert_allclose(B.unknown, joint, rtol=1e-9)
    np.testing.assert_allclose(B.known, cf.trajectory_force_crlb(model, taus, F, Q), rtol=1e-9)
    np.testing.assert_allclose(B.each[0], B.unknown, rtol=1e-12)  # one parameter: alone is all
    assert float(B.cost[0]) > 0

    def rms_unknown(sig):
        info_s = info + np.pad(np.diag(1 / np.asarray(sig) ** 2), ((T * n + d, 0), (T * n + d, 0)))
        return np.sqrt(np.trace(np.linalg.inv(info_s)[T * n:T * n + d, T * n:T * n + d]))

    np.testing.assert_allclose(B.sigma_gradient, central_difference(rms_unknown, s0, 1e-7), rtol=1e-5)

    # A trajectory whose load jumps after the first configuration: two unknown loads
    # share the parameters; the bound is on the last one.
    Fs = np.stack([F + 0.02, F, F])
    rows2 = []
    for t in range(T):
        top = np.zeros((6, T * n + 2 * d + p))
        k = 0 if t == 0 else 1
        top[:, t * n:(t + 1) * n], top[:, T * n + k * d:T * n + (k + 1) * d] = J, C
        top[:, T * n + 2 * d:] = np.eye(6)
        bottom = np.zeros((n, T * n + 2 * d + p))
        bottom[:, t * n:(t + 1) * n] = np.eye(n)
        rows2.append(np.concatenate([top, bottom]))
    info2 = sum(A.T @ W @ A for A in rows2)
    info2[T * n + 2 * d:, T * n + 2 * d:] += np.diag(1 / s0**2)
    last = slice(T * n + d, T * n + 2 * d)
    B2 = cal.force_crlb(setup, params, taus, Fs, Q)
    np.testing.assert_allclose(B2.unknown, np.linalg.inv(info2)[last, last], rtol=1e-9)
    np.testing.assert_allclose(B2.known, cf.trajectory_force_crlb(model, taus[1:], F, Q), rtol=1e-9)


def test_gravity_direction_tilts_gravity_across_itself():
    robot = cf.SpatialTendonRobot(density=7800.0, gravity=(0.0, -9.81, 0.0))
    p = cal.GravityDirection(0.2)
    g = np.asarray(cal.setup_at(cal.Setup(robot), [p], jnp.array([0.1, -0.05])).model.gravity)
    assert np.linalg.norm(g) == pytest.approx(9.81)
    angle = math.acos(np.dot(g, [0.0, -9.81, 0.0]) / 9.81**2)
    assert angle == pytest.approx(math.hypot(0.1, 0.05), rel=1e-9)
    with pytest.raises(ValueError, match="has no gravity"):
        p.check(cf.SpatialTendonRobot())


def test_setup_model_linearization_is_the_chain_rule_of_its_prediction():
    """`SetupModel.linearize` (the robot's own J and C, mapped into the sensor frame and
    scaled) against the model interface's default, `jax.jacfwd` of its `predict`."""
    robot = cf.PlanarTendonRobot()
    model = cal.SetupModel(cal.Setup(robot, tension_scale=[0.8, 1.1], frame_rotation=_rot2(0.4),
                                     frame_translation=[0.02, 0.01]))
    tau, F = jnp.array([8e-3, -4e-3]), jnp.array([0.02, -0.01])
    lin = model.linearize(tau, F)
    ref = cf.AbstractForceModel.linearize(model, tau, F)
    np.testing.assert_allclose(lin.value, ref.value, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lin.J, ref.J, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(lin.C, ref.C, rtol=1e-9, atol=1e-12)
