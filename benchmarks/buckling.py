"""The buckling loads of the default robots by the conjugate-point test: the smallest
compressive tip force (along the unloaded backbone's tangent, toward the base) at
which the equilibrium the solver finds fails `cf.ConjugatePointTest`, by bisection on
the force (40 halvings), beside Euler's load π²EI/4L² of the clamped column; and the
cost of one check against one solve.

    python benchmarks/buckling.py [--write-docs]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import contforce as cf

from _report import Report


def critical_load(stable_at, low, high, halvings=40):
    """The load where `stable_at(P)` turns False, bisected in [low, high]."""
    assert stable_at(low) and not stable_at(high)
    for _ in range(halvings):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if stable_at(mid) else (low, mid)
    return 0.5 * (low + high)


def timed(fn, repeat=20):
    jax.block_until_ready(fn())
    began = time.perf_counter()
    for _ in range(repeat):
        jax.block_until_ready(fn())
    return (time.perf_counter() - began) / repeat


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    report = Report(args.write_docs)

    planar = cf.PlanarTendonRobot()
    EI, L = float(planar.EI), float(planar.length)
    euler = np.pi**2 * EI / (4 * L**2)
    rows = []
    tau0 = jnp.zeros(planar.num_tendons)
    rows.append(("planar (the paper's robot), τ = 0", euler,
                 critical_load(lambda P: bool(planar.stability(tau0, jnp.array([-P, 0.0])).stable), 0.5 * euler,
                               2 * euler)))
    for name, robot, tensions in (
        ("spatial default (Kirchhoff), tensions 0", cf.SpatialTendonRobot(), 0.0),
        ("spatial default, four tendons at 1 N", cf.SpatialTendonRobot(), 1.0),
        ("spatial default, four tendons at 2.5 N", cf.SpatialTendonRobot(), 2.5),
        ("spatial, extensible and shearable (kirchhoff = false), tensions 0",
         cf.SpatialTendonRobot(kirchhoff=False), 0.0),
    ):
        t = jnp.full(robot.num_actuators, tensions)
        rows.append((name, euler, critical_load(
            lambda P: bool(robot.stability(t, jnp.array([0.0, 0.0, -P])).stable), 0.5 * euler, 2 * euler)))

    report.line("| robot | Euler's load π²EI/4L² (mN) | buckling load by the test (mN) | ratio |")
    report.line("|---|---|---|---|")
    for name, e, p in rows:
        report.line(f"| {name} | {e * 1e3:.3f} | {p * 1e3:.3f} | {p / e:.6f} |")

    report.line()
    report.line("A batch of 256 linearisations (`jax.vmap` of `model.linearize`, jitted, warm: the solve, J and C), "
                "random actuations and loads, with and without the check (`solver.stability`):")
    report.line()
    report.line("| robot | without (ms) | with the check (ms) | ratio | unstable |")
    report.line("|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for name, make, solver, high in (
        ("planar", cf.PlanarTendonRobot, cf.ShootingSolver, 0.012),
        ("spatial", cf.SpatialTendonRobot, cf.SpatialSolver, 2.0),
    ):
        n, d = make().num_actuators, make().load_dim
        T = jnp.asarray(rng.uniform(0.0, high, (256, n)))
        F = jnp.asarray(rng.normal(0.0, 0.03, (256, d)))
        times = []
        for robot in (make(), make(solver=solver(stability=cf.ConjugatePointTest()))):
            lin = jax.jit(jax.vmap(robot.linearize))
            times.append(timed(lambda lin=lin: lin(T, F).J, 5))
            unstable = int(jnp.sum(lin(T, F).result == cf.RESULTS.unstable))
        report.line(f"| {name} | {times[0] * 1e3:.1f} | {times[1] * 1e3:.1f} | {times[1] / times[0]:.2f} | "
                    f"{unstable} of 256 |")
    report.write("buckling", "Buckling loads by the conjugate-point test")


if __name__ == "__main__":
    main()
