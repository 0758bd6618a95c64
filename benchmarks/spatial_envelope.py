"""Every point of SPATIAL.md's envelope converges: 10,000 random points for the default
spatial robot (tensions 0–3 N each, tip force ≤ 0.1 N in any direction, tip moment
≤ 5 mN m) and for the two-segment robot, with the Newton count and the time.

Run:  python benchmarks/spatial_envelope.py [--points 10000] [--batch 1000]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import contforce as cf
from contforce.spatial import SpatialTendonRobot, two_segment_tendons


def ball(rng, n, radius):
    d = rng.normal(size=(n, 3))
    return radius * d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0, 1, (n, 1)) ** (1 / 3)


def sweep(robot, points, batch, seed):
    rng = np.random.default_rng(seed)
    tau = rng.uniform(0, 3, (points, robot.num_tendons))
    force, moment = ball(rng, points, 0.1), ball(rng, points, 5e-3)
    run = jax.jit(jax.vmap(lambda t, f, m: robot.solve(t, f, m)))
    failed, nonfinite, steps = 0, 0, []
    t0 = time.perf_counter()
    for i in range(0, points, batch):
        sl = slice(i, i + batch)
        sol = run(jnp.asarray(tau[sl]), jnp.asarray(force[sl]), jnp.asarray(moment[sl]))
        failed += int(jnp.sum(sol.result != cf.RESULTS.successful))
        nonfinite += int(jnp.sum(~jnp.all(jnp.isfinite(sol.position), axis=-1)))
        steps.append(np.asarray(sol.num_steps))
    steps = np.concatenate(steps)
    return failed, nonfinite, steps, time.perf_counter() - t0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--batch", type=int, default=1000)
    args = parser.parse_args()
    print("| robot | points | failed | NaN | Newton steps (mean / max) | time (incl. compile) |")
    print("|---|---|---|---|---|---|")
    for name, robot in [("default (4 tendons)", SpatialTendonRobot()),
                        ("two-segment (6 tendons)", SpatialTendonRobot(tendons=two_segment_tendons()))]:
        failed, nonfinite, steps, seconds = sweep(robot, args.points, args.batch, seed=0)
        print(f"| {name} | {args.points} | {failed} | {nonfinite} | {steps.mean():.2f} / {steps.max()} "
              f"| {seconds:.0f} s |", flush=True)


if __name__ == "__main__":
    main()
