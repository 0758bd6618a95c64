"""Static estimates of a known weight: the one-tendon, ten-disc robot of
`calibration_discs.py` (hanging along gravity, 2 g discs, the shape sensor at eleven
points, 1 mm per axis, the tension at 0.01 N), held at 2 N, a 50 mN weight hung from
one disc, pulling across the robot (−y, over a pulley): its direction known (the
magnitude the one unknown) or, with `--free`, not (three unknown components; the
component along the backbone is then barely observable). Each trial is one static
configuration measured `--rows` times (a static log's rows), estimated as
`contforce estimate --static` estimates it (`cf.static_load_map` of the rows; the
robot model is the truth, as after an exact calibration).

- disc known: the MAP at the true disc; coverage of its reported σ (each component
  within 2σ, and the whole vector inside its 95 % χ² ellipsoid);
- disc unknown: `cf.compare_models` over discs 3…10 by the Laplace evidence; how
  often the true disc wins.

    python benchmarks/static_estimates.py [--trials 100 --rows 10 --free] [--write-docs]
"""

from __future__ import annotations

import argparse
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import chi2

import contforce as cf
from contforce import calibration as cal

from _report import Report

L = 0.242
WEIGHT = 0.05  # N
DIRECTION = np.array([0.0, -1.0, 0.0])  # across the hanging robot (world)


def robot():
    return cf.SpatialTendonRobot(tendons=[cf.Tendon.straight(0.008, angle=0.0)], discs=10, disc_mass=2e-3,
                                 gravity=(0.0, 0.0, 9.81), sensor="shape",
                                 sensor_at=(L / 20, *(L * (k + 1) / 10 for k in range(10))))


def simulate(model, disc_at, Q, trials, rows, seed):
    """(trials, rows, m) measurements of the robot at 2 N with the weight at `disc_at`."""
    data = cal.simulate_static(cal.Setup(model), np.array([[2.0]]), Q, jax.random.key(seed), repeats=trials * rows,
                               load=[WEIGHT * DIRECTION], load_at=[disc_at])
    z = np.concatenate([data.outputs, data.tensions], axis=1)
    return jnp.asarray(z.reshape(trials, rows, -1))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--rows", type=int, default=10, help="measurements per configuration")
    parser.add_argument("--free", action="store_true", help="the force's direction unknown")
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    report = Report(args.write_docs)
    model = robot()
    Q = np.diag([1e-3**2] * 33 + [0.01**2])
    discs = model.disc_positions()[2:]  # discs 3…10
    candidates = model.point_load_candidates(discs, direction=None if args.free else DIRECTION)
    truth = WEIGHT * DIRECTION if args.free else np.array([WEIGHT])
    limit = chi2.ppf(0.95, truth.shape[0])

    known = eqx.filter_jit(lambda zs, m: jax.vmap(lambda z: cf.static_load_map(m, z, Q, P_F0=0.2**2))(zs))
    compare = eqx.filter_jit(jax.vmap(lambda zs: cf.compare_models(candidates, zs, Q, P_F0=0.2**2).posterior))
    report.line("| true disc | disc known: each component within 2σ | inside the 95 % ellipsoid | mean σ (mN) | "
                "MAP failures | disc unknown: right disc | median posterior of the truth |")
    report.line("|---|---|---|---|---|---|---|")
    totals = dict(comp=[], ell=[], right=[])
    start = time.perf_counter()
    for j, s in enumerate(discs):
        zs = simulate(model, s, Q, args.trials, args.rows, seed=j)
        est = known(zs, candidates[j])
        F, P, ok = np.asarray(est.F), np.asarray(est.F_cov), np.asarray(est.ok)
        sd = np.sqrt(np.diagonal(P, axis1=1, axis2=2))
        within = np.all(np.abs(F - truth) < 2 * sd, axis=1)
        d2 = np.einsum("ti,tij,tj->t", F - truth, np.linalg.inv(P), F - truth)
        inside = d2 < limit
        post = np.asarray(compare(zs))
        right = np.argmax(post, axis=1) == j
        totals["comp"].append(within[ok].mean())
        totals["ell"].append(inside[ok].mean())
        totals["right"].append(right.mean())
        report.line(f"| {j + 3} ({s:.4f} m) | {within[ok].mean():.1%} | {inside[ok].mean():.1%} | "
                    f"{np.mean(sd[ok]) * 1e3:.2f} | {int((~ok).sum())} | {right.mean():.1%} | "
                    f"{np.median(post[:, j]):.4f} |")
    seconds = time.perf_counter() - start
    report.line(f"| all | {np.mean(totals['comp']):.1%} | {np.mean(totals['ell']):.1%} | | | "
                f"{np.mean(totals['right']):.1%} | |\n")
    d = truth.shape[0]
    report.line(f"{args.trials} trials per disc, {args.rows} row(s) each, the direction "
                f"{'free' if args.free else 'known'}; {seconds:.0f} s in all (compilation included). Each component "
                f"within 2σ is expected in {0.9545 ** d:.1%} of trials, the ellipsoid in 95 %.")
    report.write("static_estimates" + ("_free" if args.free else ""),
                 f"Static estimates of a known weight, direction {'free' if args.free else 'known'}")


if __name__ == "__main__":
    main()
