"""Sweep configuration: a TOML file, validated whole before any work starts.

Every key is listed in the documentation's configuration reference (generated from
the registry by `contforce.apps._reference`). A list given for a
scalar case key expands into a grid. Errors are `ConfigError`s whose message names
the offending key (the CLI prints it on one line and exits with status 2). The robot
table, the model's sensor keys, the filters and their defaults come from the
applications layer (`contforce.apps`), shared with `estimate` and `sensors`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from importlib import resources

from ... import (
    MATRIX_KEYS,
    Case,
    ConfigError,
    build_model,
    case_keys,
    check_case_value,
    check_treatment,
    check_type,
    matrix,
    model_entry,
    parse_robot,
    parse_toml,
    parse_uncertainty,
    read_text,
    reject_unknown,
    resolve_case,
    table,
)

SWEEP_KEYS = {
    "trials": (int, 200, "Monte Carlo trials per configuration"),
    "seed": (int, 0, "base seed; trial i uses fold_in(PRNGKey(seed), i)"),
    "chunk_trials": (int, 64, "trials per written (resumable) chunk"),
    "device_batch": (int, 32, "trials per device per compiled call"),
}


def default_config_text() -> str:
    """The built-in default: the paper's four cases, rows fig5…fig8."""
    return resources.files(__package__).joinpath("paper.toml").read_text()


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    sweep: dict
    robot: dict
    scenarios: dict
    cases: tuple[Case, ...]
    source: str  # the TOML text it came from
    uncertainty: tuple[dict, ...] = ()  # the [[uncertainty.parameters]] tables, validated

    def resolved(self) -> dict:
        """Plain data (JSON-able): what DIR/config.json holds."""
        return {
            "sweep": self.sweep,
            "robot": self.robot,
            "scenarios": self.scenarios,
            **({"uncertainty": {"parameters": list(self.uncertainty)}} if self.uncertainty else {}),
            "cases": [
                {"name": c.name, **c.params,
                 **({"sensor_covariance": c.sensor_covariance} if c.sensor_covariance else {}),
                 **({"Sigma_F": c.Sigma_F} if c.Sigma_F else {})}
                for c in self.cases
            ],
        }

    def fingerprint(self) -> str:
        text = json.dumps(self.resolved(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def parse_config(text: str, *, source: str = "config", trials: int | None = None,
                 seed: int | None = None) -> SweepConfig:
    """Parse and validate a sweep config (TOML text); `trials`/`seed` override
    `[sweep]`. Raises `ConfigError` naming the first bad key or value."""
    raw = parse_toml(text, source)
    reject_unknown("", raw, {"sweep", "robot", "scenarios", "defaults", "case", "uncertainty"})

    sweep_raw = table("sweep", raw.get("sweep", {}))
    reject_unknown("sweep", sweep_raw, SWEEP_KEYS)
    sweep = {}
    for key, (kind, default, _) in SWEEP_KEYS.items():
        value = check_type(f"sweep.{key}", sweep_raw.get(key, default), kind)
        if value < (0 if key == "seed" else 1):
            raise ConfigError(f"sweep.{key} must be {'non-negative' if key == 'seed' else 'positive'}, got {value}")
        sweep[key] = value
    for key, override in (("trials", trials), ("seed", seed)):
        if override is not None:
            if override < (0 if key == "seed" else 1):
                raise ConfigError(f"--{key} must be {'non-negative' if key == 'seed' else 'positive'}, got {override}")
            sweep[key] = int(override)

    robot = parse_robot(table("robot", raw.get("robot", {})))
    model = build_model(robot)
    keys = case_keys(robot)
    uncertainty = parse_uncertainty(raw.get("uncertainty"), model, truth=True)
    presets = model_entry(robot.get("model", "planar")).scenarios

    scen_raw = table("scenarios", raw.get("scenarios", {}))
    scenarios = {}
    for name, spec in scen_raw.items():
        if name in presets:
            raise ConfigError(f"scenarios.{name}: {name!r} is a built-in scenario name; choose another")
        spec = table(f"scenarios.{name}", spec)
        try:
            build_scenario(robot, name, spec, model)
        except ConfigError:
            raise
        except (ValueError, TypeError) as error:
            raise ConfigError(f"scenarios.{name}: {error}") from None
        scenarios[name] = spec

    defaults = table("defaults", raw.get("defaults", {}))
    reject_unknown("defaults", defaults, {*keys, *MATRIX_KEYS})
    case_list = raw.get("case", [])
    if not isinstance(case_list, list) or not case_list:
        raise ConfigError("the config needs at least one [[case]] table")
    cases: list[Case] = []
    for i, case_raw in enumerate(case_list):
        case_raw = table(f"case[{i}]", case_raw)
        reject_unknown(f"case[{i}]", case_raw, {"name", *keys, *MATRIX_KEYS})
        name = case_raw.get("name")
        if not isinstance(name, str) or not name:
            raise ConfigError(f"case[{i}].name must be a non-empty string, got {name!r}")
        where = f"case {name!r}"
        merged = {**defaults, **case_raw}
        axes = []
        for key, (kind, default, _) in keys.items():
            value = merged.get(key, default)
            if isinstance(value, list):
                if not value:
                    raise ConfigError(f"{where}: {key} is an empty list")
                values = [check_case_value(f"{where}: {key}[{j}]", key, v, keys) for j, v in enumerate(value)]
                axes.append((key, values, True))
            else:
                if value is not None:
                    value = check_case_value(f"{where}: {key}", key, value, keys)
                axes.append((key, [value], False))
        mats = {k: matrix(f"{where}: {k}", merged[k]) if k in merged else None for k in MATRIX_KEYS}
        for combo in itertools.product(*(vals for _, vals, _ in axes)):
            params = {key: v for (key, _, _), v in zip(axes, combo)}
            grid = [f"{key}={v}" for (key, _, is_grid), v in zip(axes, combo) if is_grid]
            full = f"{name}[{','.join(grid)}]" if grid else name
            cases.append(resolve_case(full, params, mats, scenarios, robot, model))
            check_treatment(f"case {full!r}", params, uncertainty)
    names = [c.name for c in cases]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ConfigError(f"two configurations are named {dup!r}; names must be unique")
    return SweepConfig(sweep, robot, scenarios, tuple(cases), text, uncertainty)


def load_config(path: str | None, *, trials=None, seed=None) -> SweepConfig:
    """Read and validate CONFIG (or the built-in default when `path` is None)."""
    if path is None:
        return parse_config(default_config_text(), source="built-in default", trials=trials, seed=seed)
    return parse_config(read_text(path), source=path, trials=trials, seed=seed)


# --- building the objects a case describes -------------------------------------------------


def build_robot(config: SweepConfig):
    return build_model(config.robot)


def build_scenario(robot: dict, name: str, spec: dict | None, model):
    from contforce.simulation import scenario_from_spec

    presets = model_entry(robot.get("model", "planar")).scenarios
    if spec is None and name in presets:
        return presets[name](model)
    return scenario_from_spec({"name": name, **spec}, num_tendons=model.num_actuators, load_dim=model.load_dim,
                              actuation=model_entry(robot.get("model", "planar")).scenario_actuation)


def case_scenario(config: SweepConfig, case: Case, model):
    name = case.params["scenario"]
    if name is None:
        raise ConfigError(f"case {case.name!r}: give a scenario (this model has no built-in one)")
    return build_scenario(config.robot, name, config.scenarios.get(name), model)


#: The case keys of the default (planar) robot.
CASE_KEYS = case_keys({})
