"""Loads along the body: the force density on a Gaussian basis (its prior, profile and
configuration, against NumPy), its derivatives against central differences. Its
solve against the SciPy reference rod is in test_spatial.py (test_matches_scipy)."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import contforce as cf
from contforce.apps._config import ConfigError
from contforce.apps._registry import build_model, parse_robot
from contforce.spatial import DistributedForce, ForceDensity

CENTRES = (0.05, 0.1, 0.15, 0.2)


def test_distributed_force_prior_and_profile_against_numpy():
    load = DistributedForce(CENTRES, 0.04, correlation_length=0.07)
    assert load.dim == 12 and load.names[:4] == ("f1x", "f1y", "f1z", "f2x")
    mu = np.asarray(CENTRES)
    corr = np.exp(-0.5 * (mu[:, None] - mu[None, :]) ** 2 / 0.07**2)
    P = load.prior(0.3)
    np.testing.assert_allclose(P[0::3, 0::3], 0.09 * corr, rtol=1e-14)
    np.testing.assert_allclose(P[0::3, 1::3], 0.0)
    rng = np.random.default_rng(1)
    c = rng.normal(size=12)
    A = rng.normal(size=(12, 12))
    cov = A @ A.T * 1e-3
    s = np.linspace(0.0, 0.242, 7)
    f, sd = (np.asarray(a) for a in load.profile(c, s, cov))
    phi = np.exp(-0.5 * (s[:, None] - mu[None, :]) ** 2 / 0.04**2)  # (7, 4)
    np.testing.assert_allclose(f, phi @ c.reshape(4, 3), rtol=1e-12, atol=1e-15)
    for axis in range(3):
        B = np.zeros((7, 12))
        B[:, axis::3] = phi
        np.testing.assert_allclose(sd[:, axis], np.sqrt(np.einsum("ij,jk,ik->i", B, cov, B)), rtol=1e-12)
    # ∫ f ds exactly (erf), against a fine trapezoid
    density = load.density(jnp.asarray(c))
    grid = np.linspace(0.03, 0.17, 20001)
    np.testing.assert_allclose(np.asarray(density.integral(0.03, 0.17)),
                               np.trapezoid(phi_at(grid, mu, 0.04) @ c.reshape(4, 3), grid, axis=0), rtol=1e-8)
    assert DistributedForce(CENTRES).width == pytest.approx(0.05)  # default: the spacing


def phi_at(s, mu, w):
    return np.exp(-0.5 * (s[:, None] - mu[None, :]) ** 2 / w**2)


def test_distributed_load_configuration_and_bad_input():
    robot = build_model(parse_robot({"model": "spatial", "load": "distributed", "load_centres": list(CENTRES),
                                     "load_width": 0.04, "sensor": "shape"}))
    assert isinstance(robot.load, DistributedForce) and robot.load_dim == 12
    assert robot.load.correlation_length == 0.04
    for bad, match in (({"load_width": 0.04}, "applies only to load"),
                       ({"load": "distributed"}, "needs robot.load_centres"),
                       ({"load": "distributed", "load_centres": [0.1], "load_at": 0.1}, "not load_at")):
        with pytest.raises(ConfigError, match=match):
            parse_robot({"model": "spatial", **bad})
    with pytest.raises(ValueError, match="coefficients must have shape"):
        ForceDensity(CENTRES, 0.04, jnp.zeros((3, 3)))
    with pytest.raises(ValueError, match="width must be a positive"):
        DistributedForce(CENTRES, -0.01)
    with pytest.raises(TypeError, match="density must be a contforce.spatial.ForceDensity"):
        cf.SpatialTendonRobot().solve(jnp.zeros(4), density=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="load_width"):
        cf.SpatialTendonRobot(load="force", load_width=0.04)


@pytest.mark.slow
def test_distributed_load_jacobian_against_central_differences():
    """C = ∂(shape)/∂(coefficients) through the solve, against central differences."""
    robot = cf.SpatialTendonRobot(load="distributed", load_at=CENTRES, load_width=0.04, sensor="shape")
    tau = jnp.array([1.0, 0.3, 0.2, 0.5])
    c = jnp.asarray(np.random.default_rng(0).normal(0.0, 0.1, 12))
    lin = robot.linearize(tau, c)
    predict = eqx.filter_jit(lambda r, t, f: r.predict(t, f).value)
    h = 1e-4
    fd = np.stack([(np.asarray(predict(robot, tau, c.at[i].add(h))) - np.asarray(predict(robot, tau, c.at[i].add(-h))))
                   / (2 * h) for i in range(12)], axis=1)
    np.testing.assert_allclose(np.asarray(lin.C), fd, rtol=0, atol=1e-9 * np.abs(fd).max() + 1e-12)
