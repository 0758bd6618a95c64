"""Simulated calibration of a one-tendon, ten-disc robot: friction at the discs and the
direction of gravity recovered, with the stiffness, the tension scale, the tendon's
angle and the camera's frame.

The robot: the default backbone (0.242 m, 0.8 mm spring steel) hanging along gravity,
one straight tendon at 8 mm, ten discs of 2 g each (the shape sensor at eleven points,
the ten discs and halfway to the first, 1 mm per axis). The truth: Young's modulus 50 % above the nominal, the tendon turned
by 20°, a tension scale of 0.7, 4 % of the tension lost at each disc (μ = 0.0408),
gravity tilted 10° from the base tangent, the camera rotated by (0.1, −0.2, 0.3) rad
and shifted by (50, −20, 100) mm. The data: nine unloaded configurations, tensions 0
to 4 N at 0.01 N. Fitted twice: with the friction loss and the gravity direction
among the parameters, and without them (the model then has neither).

The discs' weight is a known load: the stiffness and the tension scale separate.
Turning the whole robot about its base axis (the tendon's angle, gravity's tilt
direction and the camera's rotation together) changes no measurement, so that
direction must be flagged; its invariants (the tilt's magnitude) are scored.

    python benchmarks/calibration_discs.py [--runs 100] [--write-docs]
"""

import argparse
import math
import time

import jax
import numpy as np

import contforce as cf
from contforce import calibration as cal

from _report import Report

L = 0.242
TILT = math.radians(10.0)


def robot():
    return cf.SpatialTendonRobot(tendons=[cf.Tendon.straight(0.008, angle=0.0)], discs=10, disc_mass=2e-3,
                                 gravity=(0.0, 0.0, 9.81), sensor="shape",
                                 sensor_at=(L / 20, *(L * (k + 1) / 10 for k in range(10))))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    report = Report(args.write_docs)
    model = robot()
    full = [cal.StiffnessScale(0.5), cal.TensionScale(0.3), cal.TendonAngle(0, math.radians(30)),
            cal.FrictionLoss(0.1), cal.GravityDirection(0.5), cal.SensorFrame()]
    reduced = [full[0], full[1], full[2], full[5]]
    truth = np.array([math.log(1.5), math.log(0.7), math.radians(20), -math.log(0.96),
                      TILT * math.cos(0.5), TILT * math.sin(0.5), 0.1, -0.2, 0.3, 0.05, -0.02, 0.1])
    setup = cal.setup_at(cal.Setup(model), full, truth)
    tau = np.linspace(0.0, 4.0, 9)[:, None]
    sigma = 1e-3
    Q = np.diag([sigma**2] * 33 + [0.01**2])
    names = ["bending_stiffness_scale", "tension_scale", "friction_loss", "gravity tilt (magnitude)"]
    z, rmse, rmse_reduced, flags, ok, seconds = [], [], [], {}, 0, []
    for run in range(args.runs):
        data = cal.simulate_static(setup, tau, Q, jax.random.key(run))
        t0 = time.perf_counter()
        fit = cal.calibrate(model, data, full, Q)
        jax.block_until_ready(fit.u)
        seconds.append(time.perf_counter() - t0)
        without = cal.calibrate(model, data, reduced, Q)
        ok += bool(fit.ok) and bool(without.ok)
        u, cov = np.asarray(fit.u), np.asarray(fit.u_cov)
        sd = np.sqrt(np.diag(cov))
        tilt = math.hypot(u[4], u[5])
        grad = np.zeros(12)
        grad[4:6] = u[4:6] / tilt  # the delta method for |θ|
        z.append([(u[0] - truth[0]) / sd[0], (u[1] - truth[1]) / sd[1], (u[3] - truth[3]) / sd[3],
                  (tilt - TILT) / math.sqrt(grad @ cov @ grad)])
        rmse.append(float(fit.rmse) / sigma)
        rmse_reduced.append(float(without.rmse) / sigma)
        directions = fit.unidentifiable()
        key = (f"{len(directions)}: " + "; ".join(", ".join(list(d)[:3]) for d in directions)) if directions else "none"
        flags[key] = flags.get(key, 0) + 1
    z, rmse, rmse_reduced = np.abs(np.asarray(z)), np.asarray(rmse), np.asarray(rmse_reduced)
    report.line(f"{args.runs} simulated calibrations of the one-tendon, ten-disc robot; {ok} pairs converged; first "
                f"call {seconds[0]:.1f} s (compiling), then {np.median(seconds[1:]):.2f} s each (median, the full fit)")
    report.line()
    report.line("| quantity | truth | within 2σ of the truth | within 3σ |")
    report.line("|---|---|---:|---:|")
    shown = [f"{1.5:g}", f"{0.7:g}", "0.0408 (4 % per disc)", "10°"]
    for j, name in enumerate(names):
        report.line(f"| {name} | {shown[j]} | {100 * np.mean(z[:, j] < 2):.0f} % | {100 * np.mean(z[:, j] < 3):.0f} % |")
    report.line()
    report.line("Directions flagged as not identifiable (how many: each one's three largest parameters; runs): "
                + "; ".join(f"{k}: {v}" for k, v in sorted(flags.items(), key=lambda kv: -kv[1])) + ".")
    report.line()
    report.line(f"Pooled residual RMS per coordinate / noise σ: with the friction and the gravity direction median "
                f"{np.median(rmse):.3f} (range {rmse.min():.3f}–{rmse.max():.3f}; within 10 % in "
                f"{100 * np.mean(np.abs(rmse - 1) < 0.1):.0f} % of the runs); without them median "
                f"{np.median(rmse_reduced):.3f} (range {rmse_reduced.min():.3f}–{rmse_reduced.max():.3f}).")
    report.write("calibration_discs", "Simulated calibration with friction at the discs and gravity's direction")


if __name__ == "__main__":
    main()
