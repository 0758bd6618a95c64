"""A load spread along the body, estimated from shape: the `distributed-load`
scenario's final load (a smooth bump of 0.5 N/m at 0.6 L across the default robot,
tensions [1, 0.3, 0.2, 0.3] N) on a basis of five Gaussians (centres L/5 … L, width
L/5), the shape sensor (ten discs, 0.5 or 0.1 mm per axis) and the tensions (0.125 N),
`--rows` measurements of one static configuration; `cf.static_load_map` with the
basis' smoothness prior (σ `--prior` N/m per coefficient, correlation length
L/5). Reported over `--trials` noise draws: the profile's RMS error across the
backbone (the two components across it, fx and fy, and the axial fz) beside the
RMS of its reported σ, and how often the truth lies within ±2σ of the estimate
(pointwise, 50 points along s).

    python benchmarks/distributed_load.py [--trials 50 --rows 10 --prior 0.5] [--write-docs]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import contforce as cf
from contforce.simulation import simulate_measurements
from contforce.spatial import distributed_load

from _report import Report


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--rows", type=int, default=10)
    parser.add_argument("--prior", type=float, default=0.5)
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    report = Report(args.write_docs)
    L = 0.242
    centres = tuple(np.linspace(L / 5, L, 5))
    s = np.linspace(0.0, L, 50)
    report.line(f"{args.trials} trials of {args.rows} rows each; profile errors and σ in N/m (RMS over s and trials); "
                "the true bump's peak is 0.79 N/m across the robot")
    report.line()
    report.line("| shape σ (mm) | RMS error fx, fy | RMS σ fx, fy | within ±2σ fx, fy | RMS error fz | RMS σ fz | "
                "MAP failures | s per trial |")
    report.line("|---|---|---|---|---|---|---|---|")
    for sigma_mm in (0.5, 0.1):
        robot = cf.SpatialTendonRobot(load="distributed", load_at=centres, load_width=L / 5, sensor="shape")
        truth = distributed_load(robot)
        tau, c_true = truth.tau[-1], truth.F[-1]
        Q = jnp.asarray(np.diag([(sigma_mm * 1e-3) ** 2] * robot.output_space.dim
                                + [0.125**2] * robot.num_actuators))
        z_true = cf.true_measurements(robot, cf.Scenario(jnp.tile(tau, (args.rows, 1)),
                                                         jnp.tile(c_true, (args.rows, 1))))[0]
        P0 = jnp.asarray(robot.load.prior(args.prior))
        f_true = np.asarray(robot.load.profile(c_true, s))
        errors, sds, inside, failures = [], [], [], 0
        key = jax.random.PRNGKey(0)
        began = time.perf_counter()
        for _ in range(args.trials):
            key, k = jax.random.split(key)
            zs = simulate_measurements(k, z_true, Q, space=robot.measurement_space)
            est = cf.static_load_map(robot, zs, Q, P_F0=P0)
            failures += int(est.result != cf.RESULTS.successful)
            f, sd = (np.asarray(a) for a in robot.load.profile(est.F, s, est.F_cov))
            errors.append(f - f_true)
            sds.append(sd)
            inside.append(np.abs(f - f_true) < 2 * sd)
        per_trial = (time.perf_counter() - began) / args.trials
        e, sd, ins = np.asarray(errors), np.asarray(sds), np.asarray(inside)
        rms = lambda a: float(np.sqrt(np.mean(a**2)))  # noqa: E731
        report.line(f"| {sigma_mm} | {rms(e[..., :2]):.3f} | {rms(sd[..., :2]):.3f} | {100 * ins[..., :2].mean():.1f} % | "
                    f"{rms(e[..., 2]):.3f} | {rms(sd[..., 2]):.3f} | {failures} | {per_trial:.2f} (the first "
                    f"compiles) |")
    report.write("distributed_load", "A distributed load estimated from shape")


if __name__ == "__main__":
    main()
