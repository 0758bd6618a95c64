"""Shared by the tests: the paper's robot and its sensor, one central-difference
oracle, one tree comparison, the exact Kalman filter."""

import jax
import jax.numpy as jnp
import numpy as np

import contforce as cf

#: The paper's robot, its actuation of Fig. 3 (N m) and its sensor covariance (1 mm,
#: 1°, 1 mN m), shared by the planar tests.
PAPER_ROBOT = cf.PlanarTendonRobot()
PAPER_TAU = np.array([12e-3, 6e-3])
PAPER_Q = np.diag([1e-6, 1e-6, np.radians(1.0) ** 2, 1e-6, 1e-6])

#: Trials per compiled call in every Monte Carlo of the tests (`device_batch`): one
#: width, so a filter is compiled once per scenario length whatever the trial count,
#: and the numbers do not depend on how many trials a test asks for.
DEVICE_BATCH = 8


def random_walk_start(J, C, Q, W_tau, W_F, P_F0, zs, tau0_scale=100.0):
    """The random-walk model on x = [τ, F] of a linear model, as the recursive filters
    start it: `(H, x0, P0, W)`, H = [J C; I 0], the τ prior centred on the first τ
    measurement with covariance `tau0_scale`·Q_ττ, the force prior N(0, P_F0), and the
    per-step random-walk covariance W = diag(W_tau, W_F)."""
    import numpy as np

    n, d = J.shape[1], C.shape[1]
    H = np.block([[J, C], [np.eye(n), np.zeros((n, d))]])
    x = np.concatenate([zs[0, -n:], np.zeros(d)])
    P = np.zeros((n + d, n + d))
    P[:n, :n] = tau0_scale * Q[-n:, -n:]
    P[n:, n:] = P_F0
    W = np.zeros((n + d, n + d))
    W[:n, :n], W[n:, n:] = W_tau, W_F
    return H, x, P, W


def exact_kalman(J, C, h0, Q, W_tau, W_F, P_F0, zs, tau0_scale=100.0):
    """The Kalman filter of the random-walk model on x = [τ, F] of a linear model
    z = h0 + [J C; I 0] x + v, v ~ N(0, Q), written out with NumPy: the reference for
    the recursive filters. The τ prior is centred on the first τ measurement with
    covariance `tau0_scale`·Q_ττ, the force prior is N(0, P_F0). Returns the force
    mean and covariance after every step."""
    import numpy as np

    n, d = J.shape[1], C.shape[1]
    H, x, P, W = random_walk_start(J, C, Q, W_tau, W_F, P_F0, zs, tau0_scale)
    out = []
    for t, z in enumerate(zs):
        if t > 0:
            P = P + W
        S = H @ P @ H.T + Q
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (z - h0 - H @ x)
        P = (np.eye(n + d) - K @ H) @ P
        out.append((x[n:].copy(), P[n:, n:].copy()))
    return out


def central_difference(f, x, h):
    """The Jacobian of `f` (an array to an array, evaluated in NumPy) at `x` by central
    differences with step `h` (a scalar, or one per component): the oracle the exact
    derivatives are checked against, never the product."""
    x = np.asarray(x, dtype=float)
    steps = np.broadcast_to(np.asarray(h, dtype=float), x.shape)
    columns = []
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = steps[i]
        columns.append((np.asarray(f(x + e), dtype=float) - np.asarray(f(x - e), dtype=float)) / (2 * steps[i]))
    return np.stack(columns, axis=-1).reshape(np.shape(columns[0]) + x.shape)


def tree_allclose(a, b, *, rtol=1e-7, atol=0.0) -> bool:
    """Whether two pytrees have the same structure and every leaf is close."""
    import jax

    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    return ta == tb and all(np.allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol, equal_nan=True)
                            for x, y in zip(la, lb))


class CountLowerings:
    """`with CountLowerings() as c: ...` counts the programs JAX lowered (traced and
    compiled, or loaded from the persistent cache) inside the block, as `c.count`:
    zero means every call reused a compiled program."""

    _active = []
    _registered = False

    def __enter__(self):
        import jax

        if not CountLowerings._registered:
            jax.monitoring.register_event_duration_secs_listener(CountLowerings._listen)
            CountLowerings._registered = True
        self.count = 0
        CountLowerings._active.append(self)
        return self

    def __exit__(self, *exc):
        CountLowerings._active.remove(self)

    @staticmethod
    def _listen(name, duration, **kwargs):
        if name == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            for counter in CountLowerings._active:
                counter.count += 1


#: The planar calibration tests' rig: 0.1 mm, 0.1° and 0.1 mN m per row, six
#: configurations (N m), and `planar_truth`: EI 20 % stiffer, a tension scale of 0.8, the
#: camera turned by 0.3 rad and shifted by (10, −20) mm.
PLANAR_CALIBRATION_Q = np.diag([1e-8, 1e-8, np.radians(0.1) ** 2, 1e-8, 1e-8])
PLANAR_CALIBRATION_TAU = np.array([[0, 0], [8, 0], [0, 8], [8, 8], [-8, 4], [4, -8]]) * 1e-3


def rot2(a):
    """The 2-D rotation by `a` (rad)."""
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def planar_truth(robot):
    import equinox as eqx

    from contforce import calibration as cal

    return cal.Setup(eqx.tree_at(lambda r: r.bending_stiffness, robot, robot.bending_stiffness * 1.2),
                     tension_scale=np.full(2, 0.8), frame_rotation=rot2(0.3), frame_translation=[0.01, -0.02])


class BentModel(cf.AbstractForceModel):
    """A small nonlinear model, p = tanh(Aτ + BF) + 0.3 (Aτ + BF)², cheap to compile:
    the window filters' linearisation schemes differ on it, and iterations and line
    searches do something."""

    A: jax.Array
    B: jax.Array

    num_actuators = property(lambda self: 2)
    load_dim = property(lambda self: 2)
    output_space = property(lambda self: cf.Euclidean(("p1", "p2", "p3")))

    def predict(self, tau, F):
        u = self.A @ tau + self.B @ F
        return cf.Prediction(jnp.tanh(u) + 0.3 * u**2, cf.RESULTS.successful)
