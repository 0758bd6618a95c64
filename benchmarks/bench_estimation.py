"""Monte Carlo throughput (trial-steps per second) of every filter.

Single-step latency is `benchmarks/bench_latency.py`.

Run:  python benchmarks/bench_estimation.py [--trials 1024]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import contforce as cf


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=1024)
    args = parser.parse_args()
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
    print(f"device: {jax.devices()[0].device_kind}, jax {jax.__version__}, scenario test1 "
          f"(T = {scenario.num_steps}), {args.trials} trials, batch 1024")
    print("| filter | trial-steps per second |")
    print("|---|---|")
    for name, filt in filters.items():
        kw = dict(num_trials=args.trials, seed=0, batch_size=1024)
        n = args.trials if "window" not in name else min(args.trials, 256)
        kw["num_trials"] = n
        cf.monte_carlo(robot, scenario, filt, Q, **kw)  # compile
        t = time.perf_counter()
        cf.monte_carlo(robot, scenario, filt, Q, **kw)
        dt = time.perf_counter() - t
        print(f"| {name} | {n * scenario.num_steps / dt:,.0f} |", flush=True)

    print("\nsingle-step latency (batch size 1, a real-time loop): python benchmarks/bench_latency.py")


if __name__ == "__main__":
    main()
