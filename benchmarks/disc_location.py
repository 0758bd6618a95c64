"""Which disc does a weight hang from? the disc load: a 5 g weight (49 mN)
on one of discs 3…10 of the default robot, the shape sensor (ten discs, 0.5 mm per
axis, plus the tensions at 0.125 N), the mean of 10 measurements per step, 20 steps.
Each disc in turn is the truth of `--trials` Monte Carlo trials; `cf.compare_models`
picks the disc of largest evidence.

- known direction (world −x, the magnitude unknown): the docs/models.md target, the right
  disc in >= 95 % of trials;
- free direction (the force's three components unknown): reported beside the
  union-bound prediction from each rival's least χ² on the truth's noise-free data.

    python benchmarks/disc_location.py [--trials 50 --free-trials 10]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import contforce as cf


def run(direction, trials, seed):
    robot = cf.SpatialTendonRobot(sensor="shape")
    candidates = robot.point_load_candidates(direction=direction)
    scenario = cf.disc_load(candidates[0])
    n_pts = len(robot.sensor_at)
    Q = np.diag(np.r_[np.full(3 * n_pts, 0.5e-3), np.full(robot.num_tendons, 0.125)] ** 2)
    start = time.perf_counter()
    res = cf.selection_monte_carlo(candidates, scenario, Q, num_trials=trials, num_average=10, seed=seed)
    return res, time.perf_counter() - start, scenario


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=50, help="trials per true disc, direction known")
    ap.add_argument("--free-trials", type=int, default=10, help="trials per true disc, direction free")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for label, direction, trials in (("known direction (-x)", [-1.0, 0.0, 0.0], args.trials),
                                     ("free direction", None, args.free_trials)):
        res, seconds, scenario = run(direction, trials, args.seed)
        K = len(res.accuracy)
        print(f"\n{label}: {trials} trials per disc, {seconds:.1f} s "
              f"({K * trials * K / seconds:.1f} candidate fits/s, compile included)", flush=True)
        print("disc  right   predicted>=  median posterior  MAP failures  |F| mean (mN)")
        for k in range(K):
            F = res.F_est[k]
            mag = np.linalg.norm(F, axis=1) if F.shape[1] > 1 else np.abs(F[:, 0])
            print(f"{k + 3:4d}  {res.accuracy[k]:6.1%}  {res.predicted_accuracy[k]:10.1%}  "
                  f"{np.median(res.truth_posterior[k]):16.4f}  {res.failures[k]:12d}  {np.mean(mag) * 1e3:10.2f}")
        print(f"all   {np.mean(res.accuracy):6.1%}  {np.mean(res.predicted_accuracy):10.1%}")
        print("confusion (rows: true disc 3..10, columns: picked):")
        print(res.confusion, flush=True)


if __name__ == "__main__":
    main()
