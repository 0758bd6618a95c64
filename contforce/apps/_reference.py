"""The command line's reference, generated from the parsers and the registry: the
documentation's "Configuration reference" and "The commands" pages are written from
here when the site builds, so a key's type, default and meaning are written once, where
the code reads them."""

from __future__ import annotations

from typing import Any


def _default(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _kind(kind) -> str:
    return {int: "integer", float: "number", str: "string", bool: "boolean", list: "list"}.get(
        kind, getattr(kind, "__name__", str(kind)).lower())


def key_table(title: str, keys: dict[str, tuple[type, Any, str]]) -> str:
    """A markdown table of config keys `{key: (type, default, meaning)}`."""
    rows = [f"| {title} | type | default | meaning |", "|---|---|---|---|"]
    for key, (kind, default, meaning) in keys.items():
        text = meaning.replace("|", "\\|").replace("\n", " ")
        rows.append(f"| `{key}` | {_kind(kind)} | `{_default(default)}` | {text} |")
    return "\n".join(rows)


def config_reference() -> str:
    """Every key of every config table, for every registered model (markdown)."""
    from ._cases import MATRIX_KEYS, case_keys
    from ._registry import MODELS, model_entry
    from contforce.simulation import scenario_keys

    from .commands.sensors import study_keys
    from .commands.sweep import SWEEP_KEYS

    model_entry("planar")  # the built-in entries registered
    out = [
        "A config is a TOML file. Its tables: `[sweep]` (sweeps only), `[robot]`, "
        "`[scenarios.NAME]` (sweeps), `[defaults]` and `[[case]]` (sweeps), `[estimate]` "
        "(`contforce estimate`), `[static]` (`contforce estimate --static`), `[sensors]` (`contforce "
        "sensors`), `[uncertainty]` and `[calibration]` (`contforce calibrate`). An unknown key, a wrong "
        "type or an impossible value exits with status 2 naming the key, before any work. A "
        "default of — is the filter class's own (read from the class), or unused.",
        "## `[sweep]`",
        key_table("key", SWEEP_KEYS),
    ]
    for name, entry in MODELS.items():
        robot = {} if name == "planar" else {"model": name}
        scenario = scenario_keys(entry.scenario_actuation)
        out += [
            f"## `[robot] model = \"{name}\"`",
            key_table("`[robot]` key", {"model": (str, "planar", "the robot model"), **entry.keys}),
            f"Built-in scenarios: {', '.join(f'`{s}`' for s in entry.scenarios) or 'none'}.",
            f"### `[scenarios.NAME]` tables ({name})",
            key_table("key", scenario),
            "Each profile is a table with a `kind`: `hold` (`value`), `step` (`at`, `value`), "
            "`ramp` (`from`, `to`, `start`, `stop`, held outside [start, stop]) or `sinusoid` "
            "(`amplitude`, `period` in steps, `phase` in rad); the profiles of a list are summed.",
            f"### `[[case]]`, `[defaults]` and `[estimate]` keys ({name})",
            "A list value for a case key expands into a grid (sweeps). `[estimate]` takes the same "
            "keys except `scenario` and `converge_threshold_mN`.",
            key_table("key", case_keys(robot)),
            f"### `[sensors]` keys ({name})",
            key_table("key", study_keys(robot)),
        ]
    from ._parameters import PARAMETER_KEYS
    from .commands._static_estimate import STATIC_KEYS
    from .commands.calibrate import CALIBRATION_KEYS

    out += ["## `[static]` (`contforce estimate --static`)",
            "One load estimate per configuration of a static log (the format of `contforce calibrate`); the "
            "noise is `[estimate]`'s sensor σ keys.",
            key_table("key", STATIC_KEYS)]

    out += ["## `[calibration]` (`contforce calibrate`)",
            "Besides these, the noise of one row: the robot model's sensor σ keys (as in a case).",
            key_table("key", CALIBRATION_KEYS),
            "### `[[calibration.parameters]]` tables",
            "Each has a `kind`; tendons are numbered from 1. A default of — is required (a tension "
            "scale without `tendon` is one scale for every tendon)."]
    for kind, keys in PARAMETER_KEYS.items():
        out += [key_table(f"`kind = \"{kind}\"`", keys)]
    from ._parameters import TRUTH_KEYS
    from ._uncertainty import CASE_KEYS, UNCERTAINTY_KEYS

    out += ["## `[uncertainty]` (`contforce sweep`, `contforce estimate`, `contforce sensors`)",
            "The robot's uncertain parameters. A case's (or `[estimate]`'s) `parameters` key says what its "
            "filter does with them (the keys below). In a sweep, a mismatch study: the truth is simulated with "
            "each parameter at its `truth`, and the summary's bound is the one with the parameters unknown "
            "under their prior; `estimate` takes no truth (the log is the truth); `sensors` writes the bound "
            "with them unknown, what each costs and which prior to shrink first (`nuisance.csv`).",
            key_table("key", UNCERTAINTY_KEYS),
            key_table("case key", CASE_KEYS),
            "### `[[uncertainty.parameters]]` tables",
            "The kinds of `[[calibration.parameters]]` with their keys; in a sweep every kind but "
            "`sensor_frame` and `gravity_direction`, each with its truth:"]
    for kind, keys in TRUTH_KEYS.items():
        out += [key_table(f"`kind = \"{kind}\"`", keys)]
    out += ["## Matrix keys (cases, `[defaults]`, `[estimate]`)",
            key_table("key", {k: (list, None, v) for k, v in MATRIX_KEYS.items()})]
    return "\n\n".join(out) + "\n"


def cli_reference() -> str:
    """Each command's `--help` (markdown)."""
    import argparse

    from .cli import COMMANDS, command

    out = []
    for name in COMMANDS:
        module = command(name)
        sub = argparse.ArgumentParser(prog=f"contforce {name}", description=module.PARSER.get("help"))
        module.add_arguments(sub)
        out += [f"### `contforce {name}`", "```text\n" + sub.format_help().rstrip() + "\n```"]
    return "\n\n".join(out) + "\n"
