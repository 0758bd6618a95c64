"""The `contforce` command line.

    contforce [model] [--tau-mNm T1 T2 ...] [--force-mN FX FY] [--moment-mNm M]
    contforce sweep [CONFIG.toml] --out DIR [--trials N] [--seed S] [--part I/N | --merge]
                    [--distributed [--coordinator HOST:PORT --num-processes N --process-id I]]
    contforce estimate LOG.csv --out DIR [--filter NAME] [--config CONFIG.toml]
    contforce calibrate LOG.csv --config CAL.toml --out DIR
    contforce sensors [CONFIG.toml] --out DIR
    contforce figures --out DIR

Every command validates its input before any work: a bad config, file or value
exits with status 2 and one line on stderr naming the offending key or value.

JAX's persistent compilation cache is on by default, in the user's cache directory
(`$XDG_CACHE_HOME/contforce/jax`, default `~/.cache/contforce/jax`), so that a second
run loads what the first compiled. `CONTFORCE_COMPILATION_CACHE=0` turns it off,
`CONTFORCE_COMPILATION_CACHE=DIR` puts it in DIR; a cache directory already set for
JAX (`JAX_COMPILATION_CACHE_DIR`) is left as it is.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

#: The commands in the order of `--help`; each is a module of `contforce.apps.commands`.
COMMANDS = ("model", "sweep", "estimate", "calibrate", "sensors", "figures")


def command(name: str):
    """The module of command `name` (its `PARSER`, `add_arguments` and `run`)."""
    return importlib.import_module(f"contforce.apps.commands.{name}")


def compilation_cache_dir() -> str | None:
    """Where the commands keep compiled programs (see the module docstring); None if
    turned off."""
    setting = os.environ.get("CONTFORCE_COMPILATION_CACHE", "1").strip()
    if setting.lower() in ("0", "false", "no", "off", ""):
        return None
    if setting.lower() not in ("1", "true", "yes", "on"):
        return setting
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "contforce", "jax")


def use_compilation_cache() -> None:
    """Turn on JAX's persistent compilation cache for this process (before any
    compilation), unless JAX already has a cache directory or it is turned off."""
    import jax

    if jax.config.jax_compilation_cache_dir:
        return
    path = compilation_cache_dir()
    if path is None:
        return
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as error:
        print(f"contforce: no compilation cache ({path}: {error.strerror}); every run compiles", file=sys.stderr)
        return
    jax.config.update("jax_compilation_cache_dir", path)
    # the solves' programs take seconds to compile; the many small ones are not worth a file each
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="contforce",
        description="Probabilistic deflection-based force sensing for continuum robots.",
    )
    sub = parser.add_subparsers(dest="command")
    for name in COMMANDS:
        module = command(name)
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
    use_compilation_cache()
    try:
        return command(args.command).run(args)
    except ValueError as error:  # invalid robot parameters or shapes, a ConfigError: one clear line
        print(f"contforce: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
