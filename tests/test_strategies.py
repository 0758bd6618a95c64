"""Behaviour chosen by strategy objects: each constructor keyword that names a
behaviour (a string, a bool, an int) is a convenience for a strategy, and gives the
same numbers as the strategy passed itself."""

import jax.numpy as jnp
import numpy as np
import pytest

import contforce as cf
from helpers import PAPER_Q as Q, BentModel, tree_allclose

W_TAU, W_F = np.eye(2) * (0.5e-3) ** 2, np.eye(2) * (2e-3) ** 2
SCENARIO = cf.paper_test1(num_steps=16, jump_step=4)
# The strategies are the model's business only through the model interface: a small
# nonlinear model (cheap to compile) shows each keyword is its strategy.
_r = np.random.default_rng(1)
ROBOT = BentModel(jnp.asarray(_r.normal(0, 20, (3, 2))), jnp.asarray(_r.normal(0, 8, (3, 2))))


def _run(filt):
    z_true, _ = cf.true_measurements(ROBOT, SCENARIO)
    return cf.run_filter(filt, ROBOT, z_true)


@pytest.mark.parametrize("convenience, strategy", [
    (lambda: cf.RecursiveEKF(Q, W_TAU, 0 * W_F, jump_window=6, jump_threshold=9.0),
     lambda: cf.RecursiveEKF(Q, W_TAU, 0 * W_F, jump_test=cf.JumpTest(6, 9.0))),
    (lambda: cf.IteratedEKF(Q, W_TAU, W_F, iterations=2, line_search=True),
     lambda: cf.IteratedEKF(Q, W_TAU, W_F, iterations=2, line_search=cf.BacktrackingLineSearch())),
    (lambda: cf.SlidingWindowMAP(Q, window=8, relinearize=3),
     lambda: cf.SlidingWindowMAP(Q, window=8, linearization=cf.StoredLinearization(3))),
], ids=["jump test", "line search", "stored linearisation"])
def test_a_convenience_keyword_is_its_strategy(convenience, strategy):
    a, b = _run(convenience()), _run(strategy())
    assert tree_allclose(a, b, rtol=0.0)
    assert bool(np.all(np.asarray(a.ok)))


def test_the_jump_test_changes_the_estimate_and_keeps_one_state_type():
    """The jump test is not a no-op (the comparison above can fail), and the state is
    a `GaussianState` with or without it."""
    plain = cf.RecursiveEKF(Q, W_TAU, 0 * W_F)
    jumping = cf.RecursiveEKF(Q, W_TAU, 0 * W_F, jump_test=cf.JumpTest(6, 9.0))
    assert not tree_allclose(_run(plain).F_mean, _run(jumping).F_mean, rtol=1e-6)
    z0 = jnp.zeros(5)
    assert type(plain.init(ROBOT, z0)) is type(jumping.init(ROBOT, z0)) is cf.GaussianState


def test_the_spatial_load_and_sensor_keywords_are_their_strategies():
    """The keyword forms build the very strategy objects (so every solve is the same
    program), and those map a load vector to the same loads."""
    robot = cf.SpatialTendonRobot()
    s = robot.disc_positions()[6]
    by_name = robot.measuring("shape", at=robot.disc_positions(4), orientation=True).estimating(
        "point", s, direction=[0.0, -1.0, 0.0])
    by_object = robot.measuring(cf.spatial.ShapeSensor(robot.disc_positions(4), orientation=True)).estimating(
        cf.spatial.KnownDirection(cf.spatial.PointForce(s), [0.0, -1.0, 0.0]))
    assert by_name.load_dim == by_object.load_dim == 1
    assert by_name.output_space == by_object.output_space
    assert tree_allclose(by_name.load, by_object.load, rtol=0.0)
    assert tree_allclose(by_name.sensor, by_object.sensor, rtol=0.0)
    force, moment, points = by_name.loads_of(jnp.array([0.04]))
    assert tree_allclose((force, moment, points), by_object.loads_of(jnp.array([0.04])), rtol=0.0)
    np.testing.assert_allclose(np.asarray(points[0][1]), [0.0, -0.04, 0.0])
    assert points[0][0] == s and not np.any(np.asarray(force)) and not np.any(np.asarray(moment))
    # a different load is told apart (the comparisons can fail)
    assert not tree_allclose(by_name.load, robot.estimating("point", s).load, rtol=0.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(load="camera"), "load must be one of"),
    (dict(sensor="camera"), "sensor must be one of"),
    (dict(sensor=cf.spatial.TipPoseSensor(), sensor_at=(0.1,)), "inside a sensor object"),
    (dict(load=cf.spatial.TipForce(), load_direction=[1.0, 0.0, 0.0]), "inside a load object"),
    (dict(load=cf.spatial.PointForce(0.5)), "load_at"),
    (dict(load="wrench", load_direction=[1.0, 0.0, 0.0]), "not a wrench"),
])
def test_bad_strategies_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        cf.SpatialTendonRobot(**kwargs)


def test_bad_filter_strategies_are_named():
    with pytest.raises(ValueError, match="line_search"):
        cf.IteratedEKF(Q, W_TAU, W_F, line_search="yes")
    with pytest.raises(ValueError, match="fractions"):
        cf.BacktrackingLineSearch((0.5, 0.25))
    with pytest.raises(ValueError, match="window"):
        cf.JumpTest(0)
    with pytest.raises(ValueError, match="relinearize"):
        cf.SlidingWindowMAP(Q, window=4, relinearize=4)
