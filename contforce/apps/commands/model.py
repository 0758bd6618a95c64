"""`contforce model`: the paper's robot solved at one actuation and tip load; the tip
pose, J = ∂p/∂τ, C = ∂p/∂F and their singular values (the conditioning that makes
force sensing hard), the equilibrium checked for elastic stability (the
conjugate-point test: past a buckling load the command fails, saying so). Inputs in
mN m and mN (the flags' names say so)."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

PARSER = dict(help="tip pose, J and C of the paper's robot (default)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tau-mNm", type=float, nargs="+", default=[12.0, 6.0], metavar="TAU",
                   help="tendon moments in mN m (default: 12 6, the paper's Fig. 3)")
    p.add_argument("--force-mN", type=float, nargs=2, default=[0.0, 0.0], metavar=("FX", "FY"),
                   help="tip force in mN (default: 0 0)")
    p.add_argument("--moment-mNm", type=float, default=0.0, metavar="M", help="tip moment in mN m (default 0)")
    p.add_argument("--length", type=float, default=0.242, help="backbone length in m")
    p.add_argument("--diameter", type=float, default=0.8e-3, help="backbone diameter in m")
    p.add_argument("--youngs-modulus", type=float, default=210e9, help="Young's modulus in Pa")
    for old in _RENAMED:  # the flags' former names, refused with the new one
        p.add_argument(old, nargs="*", default=None, help=argparse.SUPPRESS)


#: Former flag names (without a unit) and the names that replaced them.
_RENAMED = {"--tau": "--tau-mNm", "--force": "--force-mN", "--moment": "--moment-mNm"}


def _outcomes():
    from ...core import RESULTS

    return tuple(getattr(RESULTS, name) for name in (
        "successful", "newton_max_steps_reached", "newton_failed", "nonfinite", "integration_failed", "unstable"))


def _solve(robot, tau, F, moment):
    """The command's one program, as arrays (a traced program `cached_call` can keep):
    the pose, J, C, the outcome's index in `_outcomes()`, the Newton steps and u(0)."""
    import jax.numpy as jnp

    p, J, C, sol = robot.tip_pose_and_jacobians(tau, F, moment=moment)
    outcome = jnp.argmax(jnp.stack([sol.result == member for member in _outcomes()]))
    return p, J, C, outcome, sol.num_steps, sol.u0


def run(args: argparse.Namespace) -> int:
    import contforce as cf

    from .._exported import cached_call

    for old, new in _RENAMED.items():
        if getattr(args, old.lstrip("-")) is not None:
            print(f"contforce: {old} is now {new} (the unit is in the name)", file=sys.stderr)
            return 2
    robot = cf.PlanarTendonRobot(
        length=args.length, diameter=args.diameter, youngs_modulus=args.youngs_modulus,
        solver=cf.ShootingSolver(stability=cf.ConjugatePointTest()),
    )
    if len(args.tau_mNm) != robot.num_tendons:
        print(f"contforce: --tau-mNm needs {robot.num_tendons} values (mN m)", file=sys.stderr)
        return 2
    tau = np.asarray(args.tau_mNm) * 1e-3  # NumPy: no eager JAX operation to compile
    F = np.asarray(args.force_mN) * 1e-3
    print("contforce: solving the rod with its J and C (compiling on a first run; later runs load the "
          "compiled program from the cache) ...", file=sys.stderr, flush=True)
    began = time.perf_counter()
    p, J, C, outcome, num_steps, u0 = cached_call("model", _solve, robot, tau, F, np.asarray(args.moment_mNm * 1e-3))
    print(f"contforce: ... solved in {time.perf_counter() - began:.1f} s", file=sys.stderr, flush=True)
    result = _outcomes()[int(outcome)]
    if result != cf.RESULTS.successful:
        print(cf.RESULTS[result], file=sys.stderr)  # the message names contforce itself
        return 1
    p, J, C = (np.asarray(a) for a in (p, J, C))
    np.set_printoptions(precision=6, suppress=False, linewidth=100)
    print("contforce: planar tendon robot (Rucker & Webster 2011)")
    print(f"  L = {float(robot.length) * 1e3:.1f} mm, EI = {float(robot.EI):.6e} N m^2, "
          f"tendons end at {np.asarray(robot.tendon_terminations) * 1e3} mm")
    print(f"  tau = {np.asarray(args.tau_mNm)} mN m, F = {np.asarray(args.force_mN)} mN, "
          f"M = {args.moment_mNm} mN m")
    print(f"  Newton iterations: {int(num_steps)}, u(0) = {float(u0):.9f} 1/m; the equilibrium is elastically "
          f"stable (conjugate-point test)")
    print()
    print(f"tip pose p = [x, y, theta] = [{p[0] * 1e3:.6f} mm, {p[1] * 1e3:.6f} mm, "
          f"{p[2]:.6f} rad ({np.degrees(p[2]):.4f} deg)]")
    print()
    print("J = dp/dtau  (rows x, y [m/(N m)], theta [rad/(N m)]):")
    print(J)
    print("C = dp/dF    (rows x, y [m/N], theta [rad/N]):")
    print(C)
    sj = np.linalg.svd(J[:2], compute_uv=False)
    sc = np.linalg.svd(C[:2], compute_uv=False)
    sj, sc = np.where(sj == 0, np.nan, sj), np.where(sc == 0, np.nan, sc)  # rank one (a straight rod): no ratio
    print()
    print(f"singular values of J's position rows: {sj[0]:.4g}, {sj[1]:.4g} m/(N m) "
          f"(ratio {sj[0] / sj[1]:.0f})")
    print(f"singular values of C's position rows: {sc[0]:.4g}, {sc[1]:.4g} m/N "
          f"(ratio {sc[0] / sc[1]:.0f})")
    return 0
