"""Every filter on the paper's four cases: final force RMSE against the Cramér–Rao
bound, NEES, 3σ coverage, failures. Prints the README's table.

Run:  python benchmarks/paper_cases.py [--trials 200] [--write-docs]
(`--write-docs` also writes the table to docs/benchmarks/paper_cases.md.)
"""

import argparse

import jax.numpy as jnp
import numpy as np

import contforce as cf
from _report import Report


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write-docs", action="store_true", help="also write docs/benchmarks/paper_cases.md")
    args = parser.parse_args()
    report = Report(args.write_docs)
    robot = cf.PlanarTendonRobot()
    Q = jnp.diag(jnp.array([1e-6, 1e-6, np.radians(1.0) ** 2, 1e-6, 1e-6]))
    Sigma_F = jnp.eye(2) * 1e-4
    W_tau, W_F = jnp.eye(2) * (0.5e-3) ** 2, jnp.eye(2) * (2e-3) ** 2
    cases = [
        ("fig5", cf.paper_test1(), 1, 10),
        ("fig6", cf.paper_test1(), 10, 10),
        ("fig7", cf.paper_test2(), 1, 50),
        ("fig8", cf.paper_test2(), 100, 50),
    ]
    report.line(f"{args.trials} trials, seed {args.seed}; RMSE and bound in mN; NEES in-bounds = "
                "fraction of steps 20-99 whose mean NEES lies in the 95% chi2 bounds.")
    report.line()
    report.line("| case | filter | final RMSE | CRLB | ratio | final NEES | NEES in-bounds | 3σ coverage | failures |")
    report.line("|---|---|---|---|---|---|---|---|---|")
    ratios = {}  # filter -> case -> RMSE / bound
    for name, scenario, N, static_from in cases:
        bound = float(jnp.sqrt(jnp.trace(cf.scenario_force_crlb(robot, scenario, Q / N, static_from))))
        filters = {
            "paper EKF": cf.PaperEKF(Q / N, Sigma_F),
            "recursive EKF": cf.RecursiveEKF(Q / N, W_tau, W_F),
            "recursive EKF, jump test (W_F = 0)": cf.RecursiveEKF(Q / N, W_tau, 0 * W_F, jump_window=30),
            "iterated EKF": cf.IteratedEKF(Q / N, W_tau, W_F),
            "UKF": cf.UnscentedKF(Q / N, W_tau, W_F),
            "sliding-window MAP (50)": cf.SlidingWindowMAP(Q / N, window=50),
            "adaptive-window MAP": cf.AdaptiveWindowMAP(Q / N),
        }
        for fname, filt in filters.items():
            m = cf.monte_carlo(robot, scenario, filt, Q, num_trials=args.trials, seed=args.seed,
                               num_average=N).metrics
            lo, hi = m["nees_bounds"]
            inb = float(np.mean((m["nees"][20:] >= lo) & (m["nees"][20:] <= hi)))
            ratios.setdefault(fname, {})[name] = m["final_rmse"] / bound
            report.line(f"| {name} | {fname} | {m['final_rmse'] * 1e3:.2f} | {bound * 1e3:.2f} | "
                        f"{m['final_rmse'] / bound:.2f} | {m['final_nees']:.2f} | {inb:.2f} | "
                        f"{m['final_coverage_3sigma']:.2f} | {m['solver_failures']} |")
    report.write("paper_cases", "Every filter on the paper's four cases")
    pivot = Report(args.write_docs)
    names = [c[0] for c in cases]
    pivot.line(f"Final force RMSE / Cramér–Rao bound, {args.trials} trials, seed {args.seed} "
               "(fig5, fig6: test 1 with Q and Q/10; fig7, fig8: test 2 with Q and Q/100).")
    pivot.line()
    pivot.line("| filter | " + " | ".join(names) + " |")
    pivot.line("|---|" + "---|" * len(names))
    for fname, row in ratios.items():
        pivot.line(f"| {fname} | " + " | ".join(f"{row[c]:.2f}" for c in names) + " |")
    pivot.write("paper_cases_ratios", "How close each filter gets to the bound")


if __name__ == "__main__":
    main()
