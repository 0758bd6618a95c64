"""Monte Carlo throughput (trial-steps per second) of every filter.

Single-step latency is `benchmarks/bench_latency.py`.

Run:  python benchmarks/bench_estimation.py [--trials 1024] [--write-docs]
(`--write-docs` also writes the table to docs/benchmarks/bench_estimation.md.)
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import contforce as cf
from _report import Report


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=1024)
    parser.add_argument("--write-docs", action="store_true", help="also write docs/benchmarks/bench_estimation.md")
    args = parser.parse_args()
    report = Report(args.write_docs)
    robot = cf.PlanarTendonRobot()
    Q = jnp.diag(jnp.array([1e-6, 1e-6, np.radians(1.0) ** 2, 1e-6, 1e-6]))
    Sigma_F = jnp.eye(2) * 1e-4
    scenario = cf.paper_test1()
    W_tau, W_F = jnp.eye(2) * (0.5e-3) ** 2, jnp.eye(2) * (2e-3) ** 2
    filters = {
        "paper EKF": cf.PaperEKF(Q, Sigma_F),
        "recursive EKF": cf.RecursiveEKF(Q, W_tau, W_F),
        "recursive EKF, jump test (M = 30)": cf.RecursiveEKF(Q, W_tau, 0 * W_F, jump_window=30),
        "iterated EKF (3 iterations)": cf.IteratedEKF(Q, W_tau, W_F),
        "UKF": cf.UnscentedKF(Q, W_tau, W_F),
        "sliding-window MAP (K = 50)": cf.SlidingWindowMAP(Q, window=50),
        "adaptive-window MAP (K = 100)": cf.AdaptiveWindowMAP(Q),
    }
    report.line(f"Scenario test1 (T = {scenario.num_steps}), {args.trials} trials in one batch (256 for the "
                f"window MAPs), after compilation, on {jax.devices()[0].device_kind}, float64.")
    report.line()
    report.line("| filter | trial-steps per second |")
    report.line("|---|---|")
    for name, filt in filters.items():
        kw = dict(num_trials=args.trials, seed=0, batch_size=1024)
        n = args.trials if "window" not in name else min(args.trials, 256)
        kw["num_trials"] = n
        cf.monte_carlo(robot, scenario, filt, Q, **kw)  # compile
        t = time.perf_counter()
        cf.monte_carlo(robot, scenario, filt, Q, **kw)
        dt = time.perf_counter() - t
        report.line(f"| {name} | {n * scenario.num_steps / dt:,.0f} |")
    report.write("bench_estimation", "Monte Carlo throughput of every filter")
    print("\nsingle-step latency (batch size 1, a real-time loop): python benchmarks/bench_latency.py")


if __name__ == "__main__":
    main()
