"""Time to a filter's first Monte Carlo result (trace + compile + run) and to 64 more
trials, on the paper's test 1: what the compile budget of a new filter or model costs.

Run:  python benchmarks/bench_first_call.py [--trials 64]

Compare two trees back to back on one host spell (its speed varies by up to 2x):
`PYTHONPATH=<tree> python benchmarks/bench_first_call.py`.
"""

import argparse
import time

import numpy as np

import contforce as cf


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=64)
    args = parser.parse_args()
    robot = cf.PlanarTendonRobot()
    Q = np.diag([1e-6, 1e-6, np.radians(1.0) ** 2, 1e-6, 1e-6])
    W_tau, W_F = np.eye(2) * (0.5e-3) ** 2, np.eye(2) * (2e-3) ** 2
    scenario = cf.paper_test1()
    filters = {
        "paper EKF": cf.PaperEKF(Q, np.eye(2) * 1e-4),
        "iterated EKF": cf.IteratedEKF(Q, W_tau, W_F),
        "adaptive-window MAP": cf.AdaptiveWindowMAP(Q),
    }
    print(f"| filter | first 8 trials (trace + compile + run) | {args.trials} more trials |")
    print("|---|---|---|")
    for name, filt in filters.items():
        t = time.perf_counter()
        cf.monte_carlo(robot, scenario, filt, Q, num_trials=8, seed=1, device_batch=8)
        first = time.perf_counter() - t
        t = time.perf_counter()
        cf.monte_carlo(robot, scenario, filt, Q, num_trials=args.trials, seed=2, device_batch=8)
        print(f"| {name} | {first:.1f} s | {time.perf_counter() - t:.1f} s |", flush=True)


if __name__ == "__main__":
    main()
