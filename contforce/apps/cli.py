"""The `contforce` command line.

    contforce [model] [--tau T1 T2 ...] [--force FX FY] [--moment M]
    contforce sweep [CONFIG.toml] --out DIR [--trials N] [--seed S] [--part I/N | --merge]
                    [--distributed [--coordinator HOST:PORT --num-processes N --process-id I]]
    contforce estimate LOG.csv --out DIR [--filter NAME] [--config CONFIG.toml]
    contforce sensors [CONFIG.toml] --out DIR
    contforce figures --out DIR

Every command validates its input before any work: a bad config, file or value
exits with status 2 and one line on stderr naming the offending key or value.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: The commands in the order of `--help`; each is a module of `contforce.apps.commands`.
COMMANDS = ("model", "sweep", "estimate", "sensors", "figures")


def _command(name: str):
    return importlib.import_module(f"contforce.apps.commands.{name}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="contforce",
        description="Probabilistic deflection-based force sensing for continuum robots.",
    )
    sub = parser.add_subparsers(dest="command")
    for name in COMMANDS:
        module = _command(name)
        module.add_arguments(sub.add_parser(name, **module.PARSER))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["model", *argv]
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return _command(args.command).run(args)
    except ValueError as error:  # invalid robot parameters or shapes, a ConfigError: one clear line
        print(f"contforce: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
