"""The filters on the spatial robot (docs/models.md): final force RMSE against
the trajectory Cramér–Rao bound, NEES, 3σ coverage, failures, batched throughput of
the Monte Carlo, and the jitted single-step latency (with the solver's default settings and with its
real-time settings, `SpatialSolver(ode_solver=UnrolledRungeKutta(), steps=16, jacobian_steps=3)`).
Prints the README's tables.

The tip-pose sensor of docs/models.md (1 mm, 1°, 0.125 N per tension), the default
robot, `spatial-test1` (plain and mean of 10) and `spatial-test2` (plain and mean of
100). The random-walk filters model the tensions with W_τ = (30 mN)² per step (test 1's
tensions move 15 mN per step: twice that, the planar rule) and the force with
W_F = (2 mN)²; the jump-test EKFs with W_F = 0 or (0.3 mN)² and 30 candidate jump
times. Throughput: trial-steps per second of a second (compiled) Monte Carlo run, for
the paper EKF, the jump-test EKF and the adaptive window.

Run:  python benchmarks/spatial_cases.py [--trials 32] [--filters paper,recursive,...] [--dispatch sync] [--cores 1] [--hoist-loops]

`--cores 1` pins the process to one core before JAX starts, as a real-time loop would
(benchmarks/bench_latency.py: XLA's CPU runtime then sizes its thread pool to that
core, which a single call gains from); the Monte Carlo rows then use one core.
`--hoist-loops` also compiles each while loop into one kernel (the rest of
`cf.configure_realtime_cpu`).
"""

import argparse
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from bench_latency import step_times, use_cores  # benchmarks/ is on the path when run as a script

import contforce as cf
from contforce.spatial import spatial_test1, spatial_test2


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--filters", default="paper,recursive,jump0,jump,iterated,unscented")
    parser.add_argument("--cases", default="0,1,2,3", help="which of the four cases (0: test 1, 1: test 1 mean "
                        "of 10, 2: test 2, 3: test 2 mean of 100)")
    parser.add_argument("--latency-repeats", type=int, default=3, help="runs over the 100 steps (0: no latency table)")
    parser.add_argument("--dispatch", choices=("async", "sync"), default="async",
                        help="JAX's CPU dispatch (sync: each call runs inline, as a real-time loop wants; "
                        "see benchmarks/bench_latency.py)")
    parser.add_argument("--cores", type=int, help="run on this many cores (before JAX starts; default all)")
    parser.add_argument("--hoist-loops", action="store_true",
                        help="compile each while loop into one kernel (with --cores 1: cf.configure_realtime_cpu(1))")
    args = parser.parse_args()
    use_cores(args.cores, hoist_loops=args.hoist_loops)
    if args.dispatch == "sync":
        # Before the first computation: the CPU backend reads it when it starts.
        jax.config.update("jax_cpu_enable_async_dispatch", False)
    robot = cf.SpatialTendonRobot()
    n = robot.num_actuators
    Q = jnp.diag(jnp.array([1e-3**2] * 3 + [np.radians(1.0) ** 2] * 3 + [0.125**2] * n))
    Sigma_F = jnp.eye(3) * 1e-4
    W_tau, W_F = jnp.eye(n) * 0.03**2, jnp.eye(3) * 2e-3**2
    makers = {
        "paper": ("paper EKF", lambda Qf: cf.PaperEKF(Qf, Sigma_F)),
        "recursive": ("recursive EKF", lambda Qf: cf.RecursiveEKF(Qf, W_tau, W_F)),
        "jump0": ("recursive EKF, jump test (W_F = 0)",
                  lambda Qf: cf.RecursiveEKF(Qf, W_tau, 0 * W_F, jump_window=30)),
        "jump": ("recursive EKF, jump test (W_F = (0.3 mN)²)",
                 lambda Qf: cf.RecursiveEKF(Qf, W_tau, jnp.eye(3) * 0.3e-3**2, jump_window=30)),
        "iterated": ("iterated EKF", lambda Qf: cf.IteratedEKF(Qf, W_tau, W_F)),
        "unscented": ("UKF", lambda Qf: cf.UnscentedKF(Qf, W_tau, W_F)),
        # The window filters keep each step's linearisation and re-linearise the newest
        # step and the 3 that moved most, per iteration (8 spatial linearisations per
        # step instead of 100 or 200; on the planar paper cases the same as re-linearising
        # the whole window).
        "window": ("sliding-window MAP (50, relinearize=3)",
                   lambda Qf: cf.SlidingWindowMAP(Qf, window=50, relinearize=3)),
        # Its change-point threshold 16 is P(χ²₂ > 16) = e⁻⁸ for a 2-D force; for the
        # 3-D force the same false-alarm probability is P(χ²₃ > 18.6) (at 16 it is
        # 3.3x higher, and a false cut to a few steps can land the estimate near buckling).
        "adaptive": ("adaptive-window MAP (100, relinearize=3, threshold 18.6)",
                     lambda Qf: cf.AdaptiveWindowMAP(Qf, relinearize=3, threshold=18.6)),
    }
    chosen = args.filters.split(",")
    picked = [int(c) for c in args.cases.split(",")]
    cases = [("spatial-test1", spatial_test1(), 1, 10), ("spatial-test1", spatial_test1(), 10, 10),
             ("spatial-test2", spatial_test2(robot), 1, 50), ("spatial-test2", spatial_test2(robot), 100, 50)]
    cases = [cases[i] for i in picked]
    print(f"{args.trials} trials, seed {args.seed}, device {jax.devices()[0].device_kind}; RMSE and bound in mN; "
          "throughput in trial-steps per second (a second, compiled run)")
    print("| case | N | filter | final RMSE | CRLB | ratio | final NEES | 3σ coverage | failures | trial-steps/s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, scenario, N, static_from in cases:
        bound = float(cf.rms(cf.scenario_force_crlb(robot, scenario, Q / N, static_from)))
        for key in chosen:
            label, make = makers[key]
            def run(scenario=scenario, make=make, N=N):
                return cf.monte_carlo(robot, scenario, make(Q / N), Q, num_trials=args.trials,
                                      seed=args.seed, num_average=N).metrics

            m = run()
            rate = "—"
            if key in ("paper", "jump", "adaptive") and N == 1:
                t = time.perf_counter()
                run()
                rate = f"{args.trials * scenario.num_steps / (time.perf_counter() - t):.0f}"
            print(f"| {name} | {N} | {label} | {m['final_rmse'] * 1e3:.2f} | {bound * 1e3:.2f} | "
                  f"{m['final_rmse'] / bound:.2f} | {m['final_nees']:.2f} | {m['final_coverage_3sigma']:.2f} | "
                  f"{m['solver_failures']:.0f} | {rate} |", flush=True)

    if args.latency_repeats <= 0:
        return
    # Single-step latency: the jitted step, one measurement at a time, fed back.
    scenario = spatial_test1()
    z_true, _ = cf.true_measurements(robot, scenario)
    zs = cf.simulate_measurements(jax.random.key(0), z_true, Q, 1, robot.measurement_space)
    print()
    # The solver's default settings favour compile time (a Monte Carlo compiles once and
    # runs a batch); a real-time loop compiles once and runs one step at a time, so it
    # takes the stage-unrolled Runge-Kutta, 16 steps (the tip within 1e-9 m of the
    # converged solution over the envelope; 24 keep it within 1e-10 m) and Newton's slope
    # from a 3-step integration (the root and the derivatives are exact for those steps).
    realtime = eqx.tree_at(lambda r: r.solver, robot,
                           cf.SpatialSolver(ode_solver=cf.UnrolledRungeKutta(), steps=16, jacobian_steps=3))
    print("| filter (spatial-test1, one measurement per call) | solver | median ms | 90th percentile ms |")
    print("|---|---|---|---|")
    for key in chosen:
        label, make = makers[key]
        for solver, model in (("default", robot), ("real-time settings", realtime)):
            times, out = step_times(make(Q), model, zs, args.latency_repeats)
            if not bool(out.ok):
                raise RuntimeError(f"{label}: a model solve failed in the timed run")
            ms = np.asarray(times) * 1e3
            print(f"| {label} | {solver} | {np.median(ms):.2f} | {np.percentile(ms, 90):.2f} |", flush=True)


if __name__ == "__main__":
    main()
