"""The `contforce` command line.

    contforce [model] [--tau T1 T2 ...] [--force FX FY] [--moment M]
    contforce sweep [CONFIG.toml] --out DIR [--trials N] [--seed S] [--part I/N | --merge]
                    [--distributed [--coordinator HOST:PORT --num-processes N --process-id I]]
    contforce estimate LOG.csv --out DIR [--filter NAME] [--config CONFIG.toml]
    contforce sensors [CONFIG.toml] --out DIR
    contforce figures --out DIR

`model` (the default) solves the paper's robot at the given actuation and tip load
and prints the tip pose, J = ∂p/∂τ, C = ∂p/∂F and their singular values (the
conditioning that makes force sensing hard). Inputs in mN m and mN.

Every command validates its input before any work: a bad config, file or value
exits with status 2 and one line on stderr naming the offending key or value.
"""

from __future__ import annotations

import argparse
import re
import sys

import numpy as np


def _model(args: argparse.Namespace) -> int:
    import jax.numpy as jnp

    import contforce as cf

    robot = cf.PlanarTendonRobot(
        length=args.length, diameter=args.diameter, youngs_modulus=args.youngs_modulus
    )
    if len(args.tau) != robot.num_tendons:
        print(f"contforce: --tau needs {robot.num_tendons} values (mN m)", file=sys.stderr)
        return 2
    tau = jnp.asarray(args.tau) * 1e-3
    F = jnp.asarray(args.force) * 1e-3
    p, J, C, sol = robot.tip_pose_and_jacobians(tau, F, moment=args.moment * 1e-3)
    if not bool(sol.converged):
        print(f"contforce: {cf.RESULTS[sol.result]}", file=sys.stderr)
        return 1
    p, J, C = (np.asarray(a) for a in (p, J, C))
    np.set_printoptions(precision=6, suppress=False, linewidth=100)
    print("contforce: planar tendon robot (Rucker & Webster 2011)")
    print(f"  L = {float(robot.length) * 1e3:.1f} mm, EI = {float(robot.EI):.6e} N m^2, "
          f"tendons end at {np.asarray(robot.tendon_terminations) * 1e3} mm")
    print(f"  tau = {np.asarray(args.tau)} mN m, F = {np.asarray(args.force)} mN, "
          f"M = {args.moment} mN m")
    print(f"  Newton iterations: {int(sol.num_steps)}, u(0) = {float(sol.u0):.9f} 1/m")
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
    print()
    print(f"singular values of J's position rows: {sj[0]:.4g}, {sj[1]:.4g} m/(N m) "
          f"(ratio {sj[0] / sj[1]:.0f})")
    print(f"singular values of C's position rows: {sc[0]:.4g}, {sc[1]:.4g} m/N "
          f"(ratio {sc[0] / sc[1]:.0f})")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from .sweep import load_config, run_sweep

    from .apps import ConfigError

    part = None
    if args.part is not None:
        m = re.fullmatch(r"(\d+)/(\d+)", args.part)
        if m is None or not 1 <= int(m.group(1)) <= int(m.group(2)):
            raise ConfigError(f"--part must be I/N with 1 <= I <= N, got {args.part!r}")
        part = (int(m.group(1)), int(m.group(2)))
    if part is not None and args.merge:
        raise ConfigError("--part and --merge exclude each other: --merge only writes the summary")
    given = [flag for flag, value in (("--coordinator", args.coordinator), ("--num-processes", args.num_processes),
                                      ("--process-id", args.process_id)) if value is not None]
    if given and not args.distributed:
        raise ConfigError(f"{', '.join(given)} only apply with --distributed")
    if args.distributed:  # before anything starts JAX's backend (validating the config does)
        from .sweep import initialize_distributed

        initialize_distributed(args.coordinator, args.num_processes, args.process_id)
    config = load_config(args.config, trials=args.trials, seed=args.seed)
    rows = run_sweep(config, args.out, progress=None if not args.no_progress else False, devices=args.devices,
                     part=part, merge=args.merge)
    if rows:
        print(f"contforce: results in {args.out}/ (summary.csv, results.zarr, plots/)")
    return 0


def _estimate(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .apps import atomic_write, build_filter, build_model, check_out_dir, read_text, sensor_covariance
    from .offline import (
        estimate_from_log, log_columns, parse_estimate_config, plot_estimates, read_log, write_estimates)

    config = parse_estimate_config(read_text(args.config), source=args.config or "", filter=args.filter)
    robot = build_model(config.robot)
    t, z, extra = read_log(args.log, log_columns(robot), robot.measurement_space)
    if extra:
        print(f"contforce: note: not using column(s) {', '.join(extra)} of {args.log}", file=sys.stderr)
    out = check_out_dir(args.out)
    case = config.case
    Q = sensor_covariance(config.robot, case.params, case.sensor_covariance, robot)
    filt = build_filter(case.params, Q / case.params["average"], robot, case.Sigma_F)
    F_mean, F_cov, ok = estimate_from_log(robot, filt, z)
    out.mkdir(parents=True, exist_ok=True)
    write_estimates(out / "estimates.csv", t, F_mean, F_cov, ok, robot.load_names)
    atomic_write(out / "config.json", json.dumps(
        {"log": str(args.log), "robot": config.robot, "estimate": case.params,
         **({"sensor_covariance": case.sensor_covariance} if case.sensor_covariance else {})},
        indent=2) + "\n")
    plot_estimates(out / "estimates.png", t, F_mean, F_cov,
                   f"{case.params['filter']} filter on {Path(args.log).name}")
    sd = np.sqrt(F_cov[-1].diagonal()) * 1e3
    print(f"contforce: {len(z)} rows, filter {case.params['filter']!r}, {int((~ok).sum())} failed steps")
    final = ", ".join(f"{name} = {F_mean[-1, i] * 1e3:.2f} ± {sd[i]:.2f} mN" for i, name in enumerate(robot.load_names))
    print(f"  final force estimate: {final} (1σ)")
    print(f"contforce: wrote {out}/estimates.csv and {out}/estimates.png")
    return 0


def _sensors(args: argparse.Namespace) -> int:
    from .apps import read_text
    from .sensor_study import parse_sensor_config, run_sensor_study

    config = parse_sensor_config(read_text(args.config), source=args.config or "")
    run_sensor_study(config, args.out)
    print(f"contforce: wrote {args.out}/ (sensitivities.csv, bound_map.csv, allocation.csv, "
          "directions.csv and plots)")
    return 0


def _figures(args: argparse.Namespace) -> int:
    from .apps import check_out_dir
    from .figures import write_figures

    out = check_out_dir(args.out)
    paths = write_figures(out, seed=args.seed)
    print(f"contforce: wrote {', '.join(p.name for p in paths)} in {out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="contforce",
        description="Probabilistic deflection-based force sensing for continuum robots.",
    )
    sub = parser.add_subparsers(dest="command")
    model = sub.add_parser("model", help="tip pose, J and C of the paper's robot (default)")
    _model_arguments(model)

    sweep = sub.add_parser(
        "sweep", help="Monte Carlo sweep over scenarios, filters and noise levels",
        description="Run a Monte Carlo sweep (default: the paper's four cases fig5-fig8). "
        "Resumable: run the same command again to continue an interrupted sweep.")
    sweep.add_argument("config", nargs="?", default=None, metavar="CONFIG.toml",
                       help="sweep config (default: the built-in paper sweep)")
    sweep.add_argument("--out", required=True, metavar="DIR", help="output folder")
    sweep.add_argument("--trials", type=int, default=None, help="override [sweep] trials")
    sweep.add_argument("--seed", type=int, default=None, help="override [sweep] seed")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")
    sweep.add_argument("--part", default=None, metavar="I/N",
                       help="compute only part I of N of the chunks (a job array filling one DIR); the "
                       "last part to finish writes the summary")
    sweep.add_argument("--merge", action="store_true",
                       help="compute nothing: write the summary and plots once every chunk is in DIR")
    sweep.add_argument("--devices", type=int, default=None, metavar="N",
                       help="shard trials over the first N JAX devices (default: all); the results "
                       "do not depend on it")
    sweep.add_argument("--distributed", action="store_true",
                       help="multi-process JAX (one process per host or GPU): start jax.distributed, shard "
                       "trials over every process's devices; process 0 alone writes DIR")
    sweep.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                       help="with --distributed: process 0's address (default: $JAX_COORDINATOR_ADDRESS, "
                       "else detected under SLURM or Open MPI)")
    sweep.add_argument("--num-processes", type=int, default=None, metavar="N",
                       help="with --distributed: how many processes (default: $JAX_NUM_PROCESSES, else detected)")
    sweep.add_argument("--process-id", type=int, default=None, metavar="I",
                       help="with --distributed: this process's id, 0..N-1 (default: $JAX_PROCESS_ID, else "
                       "detected)")

    est = sub.add_parser(
        "estimate", help="estimate the tip force from a recorded log (CSV)",
        description="Run a force filter over recorded measurements. LOG.csv has a header "
        "naming the columns x, y, theta, tau1, tau2 (SI units: m, rad, N m) and optionally "
        "t (s), one row per measurement in time order.")
    est.add_argument("log", metavar="LOG.csv")
    est.add_argument("--out", required=True, metavar="DIR", help="output folder")
    est.add_argument("--filter", default=None,
                     help="paper, recursive, iterated, unscented, window or adaptive (default: [estimate] "
                     "filter in the config, else paper)")
    est.add_argument("--config", default=None, metavar="CONFIG.toml",
                     help="[robot] and [estimate] tables: the robot and the filter's noise keys")

    sen = sub.add_parser(
        "sensors", help="sensor-accuracy study: sensitivities, required accuracy, budget allocation",
        description="How accurate must the sensors be? Gradients of the Cramér–Rao bound and of a "
        "filter's Monte Carlo RMSE with respect to every sensor, the required pose accuracy over the "
        "workspace, and the optimal split of a sensor budget (default: the paper's robot and Q).")
    sen.add_argument("config", nargs="?", default=None, metavar="CONFIG.toml",
                     help="[robot] and [sensors] tables (default: the paper's robot and Q)")
    sen.add_argument("--out", required=True, metavar="DIR", help="output folder")

    fig = sub.add_parser("figures", help="regenerate the paper's Figs. 3-8 as PNGs",
                         description="Write fig3.png ... fig8.png: the paper's figures, regenerated.")
    fig.add_argument("--out", required=True, metavar="DIR", help="output folder")
    fig.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo runs (default 0)")
    return parser


def _model_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tau", type=float, nargs="+", default=[12.0, 6.0],
                   help="tendon moments in mN m (default: 12 6, the paper's Fig. 3)")
    p.add_argument("--force", type=float, nargs=2, default=[0.0, 0.0], metavar=("FX", "FY"),
                   help="tip force in mN (default: 0 0)")
    p.add_argument("--moment", type=float, default=0.0, help="tip moment in mN m (default 0)")
    p.add_argument("--length", type=float, default=0.242, help="backbone length in m")
    p.add_argument("--diameter", type=float, default=0.8e-3, help="backbone diameter in m")
    p.add_argument("--youngs-modulus", type=float, default=210e9, help="Young's modulus in Pa")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["model", *argv]
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "model":
            return _model(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "estimate":
            return _estimate(args)
        if args.command == "sensors":
            return _sensors(args)
        if args.command == "figures":
            return _figures(args)
    except ValueError as error:  # invalid robot parameters or shapes: one clear line
        print(f"contforce: {error}", file=sys.stderr)
        return 2
    parser.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())
