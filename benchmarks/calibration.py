"""Simulated calibration of the default spatial robot: does `cf.calibration.calibrate`
recover what the data can tell, within the σ it reports?

The truth: Young's modulus 50 % above the nominal, tendon 1 turned by 20°, a tension
scale of 0.7, a camera frame rotated by (0.1, −0.2, 0.3) rad and shifted by (50, −20,
100) mm. The data: nine unloaded configurations, eleven backbone points each at 1 mm
per axis, tensions at 0.01 N. Calibrated: the bending-stiffness scale (σ 0.5 on its
log), the tension scale (σ 0.3), tendon 1's angle (σ 30°) and the frame (unknown,
started from the data). Unloaded shapes see the stiffness and the tension scale only
through their ratio: the report must flag that direction, and the ratio, the angle
and the frame must each lie within 2σ of the truth in ≥ 95 % of the runs, with the
pooled residual within 10 % of the noise.

    python benchmarks/calibration.py [--runs 100] [--write-docs]
"""

import argparse
import math
import time

import jax
import numpy as np

import contforce as cf
from contforce import calibration as cal

from _report import Report


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    report = Report(args.write_docs)

    L = 0.242
    robot = cf.SpatialTendonRobot(sensor="shape", sensor_at=tuple(L * (k + 1) / 11 for k in range(11)))
    params = [cal.StiffnessScale(0.5), cal.TensionScale(0.3), cal.TendonAngle(0, math.radians(30)),
              cal.SensorFrame()]
    truth = np.array([math.log(1.5), math.log(0.7), math.radians(20), 0.1, -0.2, 0.3, 0.05, -0.02, 0.1])
    setup = cal.Setup(robot)
    k = 0
    for p in params:
        m = p.dim(robot)
        setup = p.apply(setup, truth[k:k + m])
        k += m
    tau = np.array([[0, 0, 0, 0], [2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 2], [1.5, 1, 0, 0],
                    [0, 1, 1.5, 0], [0, 0, 1, 1.5], [1, 0, 0, 1.5]], float)
    sigma = 1e-3
    Q = np.diag([sigma**2] * 33 + [0.01**2] * 4)

    names = ["tension/stiffness ratio", "tendon1_angle", "frame_rx", "frame_ry", "frame_rz", "frame_x", "frame_y",
             "frame_z"]
    z, rmse, flagged, ok, seconds = [], [], 0, 0, []
    for run in range(args.runs):
        data = cal.simulate_static(setup, tau, Q, jax.random.key(run))
        t0 = time.perf_counter()
        fit = cal.calibrate(robot, data, params, Q)
        jax.block_until_ready(fit.u)
        seconds.append(time.perf_counter() - t0)
        ok += bool(fit.ok)
        u, cov = np.asarray(fit.u), np.asarray(fit.u_cov)
        # The identifiable combinations: log(s_T / s_E), and the angle and frame.
        a = np.zeros(9)
        a[1], a[0] = 1.0, -1.0
        ratio_z = (a @ u - a @ truth) / math.sqrt(a @ cov @ a)
        z.append([ratio_z, *((u[2:] - truth[2:]) / np.sqrt(np.diag(cov)[2:]))])
        rmse.append(float(fit.rmse) / sigma)
        directions = fit.unidentifiable()
        flagged += len(directions) == 1 and set(directions[0]) == {"bending_stiffness_scale", "tension_scale"}
    z = np.abs(np.asarray(z))
    rmse = np.asarray(rmse)
    report.line(f"{args.runs} simulated calibrations; {ok} converged; the stiffness–tension-scale direction "
                f"flagged as not identifiable in {flagged}; first call {seconds[0]:.1f} s (compiling), then "
                f"{np.median(seconds[1:]):.2f} s each (median)")
    report.line()
    report.line("| identifiable quantity | within 2σ of the truth | within 3σ |")
    report.line("|---|---:|---:|")
    for j, name in enumerate(names):
        report.line(f"| {name} | {100 * np.mean(z[:, j] < 2):.0f} % | {100 * np.mean(z[:, j] < 3):.0f} % |")
    report.line(f"| all eight together | {100 * np.mean(z < 2):.1f} % | {100 * np.mean(z < 3):.1f} % |")
    report.line()
    report.line(f"A calibrated 2σ (3σ) covers 95.4 % (99.7 %); with {args.runs} runs one quantity's share has a "
                f"standard error of {100 * math.sqrt(0.954 * 0.046 / args.runs):.1f} points.")
    report.line()
    report.line(f"Pooled residual RMS per coordinate / noise σ: median {np.median(rmse):.3f}, range "
                f"{rmse.min():.3f}–{rmse.max():.3f} (within 10 %: {100 * np.mean(np.abs(rmse - 1) < 0.1):.0f} % "
                "of the runs).")
    report.write("calibration", "Simulated calibration of the spatial robot")


if __name__ == "__main__":
    main()
