"""Speed of the shooting solver: contforce (jit + vmap) against plain SciPy shooting.

Run:  python benchmarks/bench_mechanics.py [--points 4096] [--scipy-points 64]

Prints per-point times of `tip_pose` and `jacobians` batched over random points
(|τ| ≤ 20 mN m, |F| ≤ 50 mN), the single-call latency, the same for a SciPy baseline
(DOP853 + secant root find, J and C by central differences) measured in the same run,
and the tip-pose error of both against a tight SciPy reference.
"""

import argparse
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root_scalar

import contforce as cf


def scipy_tip_pose(robot, tau, F, rtol=1e-10, atol=1e-12):
    """The obvious alternative: solve_ivp over two segments inside a secant root find."""
    L, EI = float(robot.length), float(robot.EI)
    fx, fy = F

    def rhs(s, y):
        return [np.cos(y[2]), np.sin(y[2]), y[3], (fx * np.sin(y[2]) - fy * np.cos(y[2])) / EI]

    def shoot(u0):
        y = solve_ivp(rhs, (0, L / 2), [0, 0, 0, u0], method="DOP853", rtol=rtol, atol=atol).y[:, -1]
        y[3] -= tau[0] / EI
        return solve_ivp(rhs, (L / 2, L), y, method="DOP853", rtol=rtol, atol=atol).y[:, -1]

    guess = (tau[0] + tau[1]) / EI
    root = root_scalar(lambda u: shoot(u)[3] - tau[1] / EI, x0=guess, x1=guess + 1e-3,
                       method="secant", xtol=1e-12)
    return shoot(root.root)[:3]


def scipy_jacobians(robot, tau, F, h=1e-7):
    x = np.concatenate([tau, F])
    cols = []
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        up = scipy_tip_pose(robot, (x + e)[:2], (x + e)[2:])
        down = scipy_tip_pose(robot, (x - e)[:2], (x - e)[2:])
        cols.append((up - down) / (2 * h))
    J = np.stack(cols, axis=1)
    return J[:, :2], J[:, 2:]


def timeit(fn, repeat):
    out = fn()
    jax.block_until_ready(out)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=4096)
    parser.add_argument("--scipy-points", type=int, default=48)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()

    robot = cf.PlanarTendonRobot()
    rng = np.random.default_rng(0)
    n = args.points
    taus = rng.uniform(-20e-3, 20e-3, (n, 2))
    d = rng.normal(size=(n, 2))
    Fs = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0, 50e-3, (n, 1))
    taus_j, Fs_j = jnp.asarray(taus), jnp.asarray(Fs)

    pose_batch = jax.jit(jax.vmap(lambda t, f: robot.tip_pose(t, f, throw=False)))
    jac_batch = jax.jit(jax.vmap(lambda t, f: robot.jacobians(t, f, throw=False)))
    t_pose = timeit(lambda: pose_batch(taus_j, Fs_j), args.repeat) / n
    t_jac = timeit(lambda: jac_batch(taus_j, Fs_j), args.repeat) / n
    steps = jax.jit(jax.vmap(lambda t, f: robot.solve(t, f).num_steps))(taus_j, Fs_j)

    t0, f0 = taus_j[0], Fs_j[0]
    lat_pose = timeit(lambda: robot.tip_pose(t0, f0), 50)
    lat_jac = timeit(lambda: robot.jacobians(t0, f0), 50)

    m = args.scipy_points
    t = time.perf_counter()
    ref_fast = np.array([scipy_tip_pose(robot, taus[i], Fs[i]) for i in range(m)])
    s_pose = (time.perf_counter() - t) / m
    t = time.perf_counter()
    for i in range(m // 4):
        scipy_jacobians(robot, taus[i], Fs[i])
    s_jac = (time.perf_counter() - t) / (m // 4)

    tight = np.array([scipy_tip_pose(robot, taus[i], Fs[i], rtol=1e-13, atol=1e-15) for i in range(m)])
    ours = np.asarray(pose_batch(taus_j[:m], Fs_j[:m]))
    err_ours = np.abs(ours[:, :2] - tight[:, :2]).max()
    err_scipy = np.abs(ref_fast[:, :2] - tight[:, :2]).max()

    us = 1e6
    print(f"device: {jax.devices()[0].device_kind} ({platform.processor() or platform.machine()}), "
          f"jax {jax.__version__}, {n} random points, |tau| <= 20 mNm, |F| <= 50 mN")
    print(f"Newton iterations: mean {float(steps.mean()):.2f}, max {int(steps.max())}")
    print()
    print("| quantity | contforce | SciPy baseline | speed-up |")
    print("|---|---|---|---|")
    print(f"| tip_pose, batched, per point | {t_pose*us:.2f} us | {s_pose*us:.0f} us | {s_pose/t_pose:.0f}x |")
    print(f"| J and C, batched, per point | {t_jac*us:.2f} us | {s_jac*us:.0f} us | {s_jac/t_jac:.0f}x |")
    print(f"| tip_pose, single call | {lat_pose*us:.0f} us | {s_pose*us:.0f} us | {s_pose/lat_pose:.1f}x |")
    print(f"| J and C, single call | {lat_jac*us:.0f} us | {s_jac*us:.0f} us | {s_jac/lat_jac:.1f}x |")
    print(f"| max tip-position error vs DOP853 at rtol 1e-13 | {err_ours:.1e} m | {err_scipy:.1e} m | |")


if __name__ == "__main__":
    main()
