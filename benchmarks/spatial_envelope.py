"""Every point of the envelope converges: 10,000 random points for the default
spatial robot (tensions 0–3 N each, tip force ≤ 0.1 N in any direction, tip moment
≤ 5 mN m) and for the two-segment robot, with the Newton count and the time.

Run:  python benchmarks/spatial_envelope.py [--points 10000] [--batch 1000] [--solver NAME] [--steps N]

`--solver` runs the envelope with one of `benchmarks/spatial_peers.py`'s tuned settings
instead of the default solver ("dopri8-newton": 3 Dormand--Prince 8(7) steps, Newton's
slope from one Tsit5 step; "dopri8-chord": 2 steps, that slope kept from the first
iteration; `--steps` another Dormand--Prince step count), and reports how far their
converged tips are from the default solver's. Where their slope fails, the solve is
retried by exact Newton (`SpatialSolver.retry_exact`), counted in the Newton steps.
"""

import argparse
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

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
    failed, nonfinite, steps, tips = 0, 0, [], []
    t0 = time.perf_counter()
    for i in range(0, points, batch):
        sl = slice(i, i + batch)
        sol = run(jnp.asarray(tau[sl]), jnp.asarray(force[sl]), jnp.asarray(moment[sl]))
        failed += int(jnp.sum(sol.result != cf.RESULTS.successful))
        nonfinite += int(jnp.sum(~jnp.all(jnp.isfinite(sol.position), axis=-1)))
        steps.append(np.asarray(sol.num_steps))
        tips.append(np.asarray(sol.position))
    steps = np.concatenate(steps)
    return failed, nonfinite, steps, time.perf_counter() - t0, np.concatenate(tips)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--solver", choices=("default", "dopri8-newton", "dopri8-chord"), default="default")
    parser.add_argument("--steps", type=int, default=None,
                        help="Dormand--Prince steps of a tuned setting (default: its own, 3 or 2)")
    args = parser.parse_args()
    tuned = None
    if args.solver != "default":
        from spatial_peers import _dopri8  # this folder's peer benchmark: its tuned settings

        tuned = (_dopri8(args.steps or 3, optx.Newton(rtol=1e-10, atol=1e-10)) if args.solver == "dopri8-newton"
                 else _dopri8(args.steps or 2, optx.Chord(rtol=1e-10, atol=1e-10)))
    print("| robot | points | failed | NaN | Newton steps (mean / max) | time (incl. compile) |"
          + (" tip vs default solver (max / 99th pct. of converged) |" if tuned else ""))
    print("|---|---|---|---|---|---|" + ("---|" if tuned else ""))
    for name, robot in [("default (4 tendons)", SpatialTendonRobot()),
                        ("two-segment (6 tendons)", SpatialTendonRobot(tendons=two_segment_tendons()))]:
        extra = ""
        if tuned:
            tips0 = sweep(robot, args.points, args.batch, seed=0)[4]
            robot = eqx.tree_at(lambda r: r.solver, robot, tuned)
        failed, nonfinite, steps, seconds, tips = sweep(robot, args.points, args.batch, seed=0)
        if tuned:
            err = np.linalg.norm(tips - tips0, axis=1)
            err = err[np.isfinite(err)]
            extra = f" {err.max():.1e} / {np.percentile(err, 99):.1e} m |"
        print(f"| {name} | {args.points} | {failed} | {nonfinite} | {steps.mean():.2f} / {steps.max()} "
              f"| {seconds:.0f} s |{extra}", flush=True)


if __name__ == "__main__":
    main()
