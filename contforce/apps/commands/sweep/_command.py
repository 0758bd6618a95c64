"""`contforce sweep`: the command line of the Monte Carlo sweep."""

from __future__ import annotations

import argparse
import re


PARSER = dict(help="Monte Carlo sweep over scenarios, filters and noise levels",
        description="Run a Monte Carlo sweep (default: the paper's four cases fig5-fig8). "
        "Resumable: run the same command again to continue an interrupted sweep.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", default=None, metavar="CONFIG.toml",
                       help="sweep config (default: the built-in paper sweep)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--trials", type=int, default=None, help="override [sweep] trials")
    p.add_argument("--seed", type=int, default=None, help="override [sweep] seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--part", default=None, metavar="I/N",
                       help="compute only part I of N of the chunks (a job array filling one DIR); the "
                       "last part to finish writes the summary")
    p.add_argument("--merge", action="store_true",
                       help="compute nothing: write the summary and plots once every chunk is in DIR")
    p.add_argument("--devices", type=int, default=None, metavar="N",
                       help="shard trials over the first N JAX devices (default: all); the results "
                       "do not depend on it")
    p.add_argument("--distributed", action="store_true",
                       help="multi-process JAX (one process per host or GPU): start jax.distributed, shard "
                       "trials over every process's devices; process 0 alone writes DIR")
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                       help="with --distributed: process 0's address (default: $JAX_COORDINATOR_ADDRESS, "
                       "else detected under SLURM or Open MPI)")
    p.add_argument("--num-processes", type=int, default=None, metavar="N",
                       help="with --distributed: how many processes (default: $JAX_NUM_PROCESSES, else detected)")
    p.add_argument("--process-id", type=int, default=None, metavar="I",
                       help="with --distributed: this process's id, 0..N-1 (default: $JAX_PROCESS_ID, else "
                       "detected)")


def run(args: argparse.Namespace) -> int:
    from ... import ConfigError
    from ._config import load_config
    from ._run import initialize_distributed, run_sweep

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
        initialize_distributed(args.coordinator, args.num_processes, args.process_id)
    config = load_config(args.config, trials=args.trials, seed=args.seed)
    rows = run_sweep(config, args.out, progress=None if not args.no_progress else False, devices=args.devices,
                     part=part, merge=args.merge)
    if rows:
        print(f"contforce: results in {args.out}/ (summary.csv, results.zarr, plots/)")
    return 0
