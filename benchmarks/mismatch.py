"""A mismatch study through `contforce sweep`: the truth's bending stiffness 10 %
below the model's (prior σ 10 % on its log: a 1σ error), filtered by the nominal
model, by the filter that estimates the stiffness with the load and by the one that
considers it (Schmidt–Kalman). The paper's four cases (tests 1 and 2, the plain and
the averaged sensor) and spatial-test1 (plain sensor); the recursive EKF with its
jump test and no force random walk, and the UKF (a force random walk of 2 mN per
step) considering the stiffness. NEES against its two-sided 95 % band; the final
RMSE against the bound with the stiffness unknown under its prior (at the truth,
every run of a constant load an unknown).

    python benchmarks/mismatch.py [--trials 200] [--spatial-trials 64] [--write-docs]

The parameter-estimating filters' load also holds the stiffness; only the force is
scored.
"""

import argparse
import tempfile
import time
from pathlib import Path

from _report import Report

CASES = [("test1", "test1", 1), ("test1-mean10", "test1", 10), ("test2", "test2", 1), ("test2-mean100", "test2", 100)]

UNCERTAINTY = """
[[uncertainty.parameters]]
kind = "stiffness_scale"
sigma = 0.1
truth = 0.9
"""


def config(trials: int, spatial: bool, mismatch: bool) -> str:
    """The sweep: with `mismatch`, the truth 10 % softer and the three treatments (the
    EKF) and the considering UKF; without, the same cases with the model right and the
    nominal filters only (the control)."""
    text = f"[sweep]\ntrials = {trials}\ndevice_batch = 32\nchunk_trials = {trials}\n"
    text += '\n[robot]\nmodel = "spatial"\n' if spatial else ""
    text += UNCERTAINTY if mismatch else ""
    # the jump test's default threshold: the χ²_d tail of e⁻⁸ (16 planar, 18.57 spatial)
    text += "\n[defaults]\nfilter = 'recursive'\njump_window = 30\nprocess_force_sigma_mN = 0.0\n"
    cases = [("spatial-test1", "spatial-test1", 1)] if spatial else CASES
    for name, scenario, average in cases:
        text += f"\n[[case]]\nname = '{name}'\nscenario = '{scenario}'\naverage = {average}\n"
        if mismatch:
            text += "parameters = ['nominal', 'estimate', 'consider']\n"
        text += (f"\n[[case]]\nname = '{name}-ukf'\nscenario = '{scenario}'\naverage = {average}\n"
                 "filter = 'unscented'\nprocess_force_sigma_mN = 2.0\n"
                 + ("parameters = 'consider'\n" if mismatch else ""))
    return text


def run(text: str, report: Report, label: str) -> None:
    from contforce.apps.commands.sweep import parse_config, run_sweep

    config = parse_config(text)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        rows = run_sweep(config, Path(out), progress=False, echo=lambda *a, **k: None)
        wall = time.perf_counter() - t0
    report.line(f"{label}: {rows[0]['trials']} trials per configuration, {wall:.0f} s for the sweep "
                "(compilation included).")
    report.line()
    report.line("| case | filter | parameters | final RMSE (mN) | bound (mN) | RMSE / bound | final NEES "
                "| NEES 95 % band | 3σ coverage | failed steps |")
    report.line("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        case = r["name"].split("[")[0]
        inside = r["nees_lower_95"] <= r["final_nees"] <= r["nees_upper_95"]
        report.line(f"| {case.removesuffix('-ukf')} | {r['filter']} | {r.get('parameters', 'nominal')} | {r['final_force_rmse_mN']:.2f} | {r['final_force_crlb_mN']:.2f} "
                    f"| {r['rmse_to_crlb']:.2f} | {r['final_nees']:.2f}{'' if inside else ' (outside)'} "
                    f"| {r['nees_lower_95']:.2f} – {r['nees_upper_95']:.2f} | {r['final_coverage_3sigma']:.3f} "
                    f"| {r['solver_failures']} |")
    report.line()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--spatial-trials", type=int, default=64)
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    report = Report(args.write_docs)
    for spatial, trials, robot in ((False, args.trials, "The paper's robot"),
                                   (True, args.spatial_trials, "The default spatial robot (tip pose)")):
        if trials:
            run(config(trials, spatial, True), report,
                f"{robot}, the truth 10 % softer (bound: the stiffness unknown, σ 10 %)")
            run(config(trials, spatial, False), report,
                f"{robot}, no mismatch, the control (bound: the model known, the final static run)")
    report.write("mismatch", "Model mismatch: the truth's stiffness 10 % off")


if __name__ == "__main__":
    main()
