"""Sweep configuration: a TOML file, validated whole before any work starts.

Every key is documented in the README ("Sweep configuration"). A list given for a
scalar case key expands into a grid. Errors are `ConfigError`s whose message names
the offending key (the CLI prints it on one line and exits with status 2).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np


class ConfigError(ValueError):
    """A bad config file, key or value; the message names it."""


FILTERS = ("paper", "recursive", "iterated", "unscented", "window", "adaptive")
PRESET_SCENARIOS = ("test1", "test2")

SWEEP_KEYS = {
    "trials": (int, 200, "Monte Carlo trials per configuration"),
    "seed": (int, 0, "base seed; trial i uses fold_in(PRNGKey(seed), i)"),
    "chunk_trials": (int, 64, "trials per written (resumable) chunk"),
    "device_batch": (int, 32, "trials per device per compiled call"),
}
ROBOT_KEYS = {
    "length": (float, 0.242, "backbone length (m)"),
    "diameter": (float, 0.8e-3, "backbone diameter (m)"),
    "youngs_modulus": (float, 210e9, "Young's modulus (Pa)"),
    "tendon_terminations": (list, None, "arc lengths where the tendons end (m); default L/2, L"),
}

#: Scalar case keys: type, default (None: the filter's own default), meaning. A list
#: value expands into a grid.
CASE_KEYS: dict[str, tuple[type, Any, str]] = {
    "scenario": (str, "test1", "'test1', 'test2' (the paper's) or a [scenarios] table name"),
    "filter": (str, "paper", "one of " + ", ".join(FILTERS)),
    "average": (int, 1, "raw measurements averaged per step (the filter is told Q/average)"),
    "position_sigma_mm": (float, 1.0, "tip-position sensor σ per axis (mm)"),
    "angle_sigma_deg": (float, 1.0, "tip-angle sensor σ (deg)"),
    "tau_sigma_mNm": (float, 1.0, "actuator-moment sensor σ per tendon (mN m)"),
    "Sigma_F_mN2": (float, 100.0, "paper filter: input force variance per axis (mN²)"),
    "process_tau_sigma_mNm": (float, 0.5, "recursive/iterated/unscented: τ random-walk σ per step (mN m)"),
    "process_force_sigma_mN": (float, 2.0, "recursive/iterated/unscented: force random-walk σ per step (mN); may be 0"),
    "jump_window": (int, 0, "recursive: candidate force-jump times in its jump test, in steps (0: no test)"),
    "jump_threshold": (float, 16.0, "recursive: χ²₂ threshold of the jump test"),
    "prior_force_sigma_mN": (float, None, "force prior σ per axis (mN); default 50, window and adaptive 200"),
    "window": (int, None, "window: steps in the sliding window (default 50); adaptive: steps buffered (default 100)"),
    "change_threshold": (float, 16.0, "adaptive: χ²₂ threshold of the change-point test"),
    "iterations": (int, None, "iterated: Gauss–Newton iterations per step (default 3); window, adaptive: per step (default 2)"),
    "converge_threshold_mN": (float, 5.0, "|error| below which a trial counts as converged (mN)"),
}
#: Matrix-valued case keys (SI), which override the σ keys when given.
MATRIX_KEYS = {
    "sensor_covariance": "raw-measurement covariance Q (SI: m², rad², (N m)²), (3+n)×(3+n)",
    "Sigma_F": "paper filter input force covariance (N²), 2×2",
}
POSITIVE = {"average", "window", "iterations", "position_sigma_mm", "angle_sigma_deg",
            "tau_sigma_mNm", "Sigma_F_mN2", "change_threshold", "jump_threshold", "process_tau_sigma_mNm",
            "prior_force_sigma_mN", "converge_threshold_mN"}


def default_config_text() -> str:
    """The built-in default: the paper's four cases, rows fig5…fig8."""
    return resources.files("contforce.sweep").joinpath("paper.toml").read_text()


@dataclasses.dataclass(frozen=True)
class Case:
    """One configuration (a row of summary.csv), every key resolved."""

    name: str
    params: dict  # the resolved scalar keys, in CASE_KEYS order
    sensor_covariance: list | None
    Sigma_F: list | None


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    sweep: dict
    robot: dict
    scenarios: dict
    cases: tuple[Case, ...]
    source: str  # the TOML text it came from

    def resolved(self) -> dict:
        """Plain data (JSON-able): what DIR/config.json holds."""
        return {
            "sweep": self.sweep,
            "robot": self.robot,
            "scenarios": self.scenarios,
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


def _check_type(where: str, value, kind: type):
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where} must be finite, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return int(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if kind is list:
        if not isinstance(value, list):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        return [_check_type(f"{where}[{i}]", v, float) for i, v in enumerate(value)]
    raise AssertionError(kind)


def _table(where: str, value) -> dict:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a table, got {value!r}")
    return dict(value)


def _unknown(where: str, table: Mapping, allowed) -> None:
    extra = [k for k in table if k not in allowed]
    if extra:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"unknown key '{prefix}{extra[0]}' (allowed: {', '.join(sorted(allowed))})")


def _matrix(where: str, value) -> list:
    if not (isinstance(value, list) and value and all(isinstance(r, list) for r in value)):
        raise ConfigError(f"{where} must be a matrix (a list of rows), got {value!r}")
    rows = [[_check_type(f"{where}[{i}][{j}]", v, float) for j, v in enumerate(r)]
            for i, r in enumerate(value)]
    arr = np.asarray(rows) if len({len(r) for r in rows}) == 1 else None
    if arr is None or arr.shape[0] != arr.shape[1]:
        raise ConfigError(f"{where} must be a square matrix")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
        raise ConfigError(f"{where} must be symmetric")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ConfigError(f"{where} is not positive definite") from None
    return rows


def _check_case_value(where: str, key: str, value):
    kind = CASE_KEYS[key][0]
    value = _check_type(where, value, kind)
    if key in POSITIVE and value <= 0:
        raise ConfigError(f"{where} must be positive, got {value!r}")
    if key in ("jump_window", "process_force_sigma_mN") and value < 0:
        raise ConfigError(f"{where} must be zero or positive, got {value!r}")
    if key == "filter" and value not in FILTERS:
        raise ConfigError(f"{where} must be one of {', '.join(FILTERS)}, got {value!r}")
    return value


def parse_config(text: str, *, source: str = "config", trials: int | None = None,
                 seed: int | None = None) -> SweepConfig:
    """Parse and validate a sweep config (TOML text); `trials`/`seed` override
    `[sweep]`. Raises `ConfigError` naming the first bad key or value."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: not valid TOML: {error}") from None
    _unknown("", raw, {"sweep", "robot", "scenarios", "defaults", "case"})

    sweep_raw = _table("sweep", raw.get("sweep", {}))
    _unknown("sweep", sweep_raw, SWEEP_KEYS)
    sweep = {}
    for key, (kind, default, _) in SWEEP_KEYS.items():
        value = _check_type(f"sweep.{key}", sweep_raw.get(key, default), kind)
        if value < (0 if key == "seed" else 1):
            raise ConfigError(f"sweep.{key} must be {'non-negative' if key == 'seed' else 'positive'}, got {value}")
        sweep[key] = value
    for key, override in (("trials", trials), ("seed", seed)):
        if override is not None:
            if override < (0 if key == "seed" else 1):
                raise ConfigError(f"--{key} must be {'non-negative' if key == 'seed' else 'positive'}, got {override}")
            sweep[key] = int(override)

    robot_raw = _table("robot", raw.get("robot", {}))
    _unknown("robot", robot_raw, ROBOT_KEYS)
    robot = {}
    for key, (kind, default, _) in ROBOT_KEYS.items():
        if key in robot_raw:
            robot[key] = _check_type(f"robot.{key}", robot_raw[key], kind)
        elif default is not None:
            robot[key] = default
    _build_robot(robot)  # validates the values (names the field)

    scen_raw = _table("scenarios", raw.get("scenarios", {}))
    scenarios = {}
    for name, spec in scen_raw.items():
        if name in PRESET_SCENARIOS:
            raise ConfigError(f"scenarios.{name}: {name!r} is a built-in scenario name; choose another")
        spec = _table(f"scenarios.{name}", spec)
        try:
            build_scenario(name, spec, _num_tendons(robot))
        except ConfigError:
            raise
        except (ValueError, TypeError) as error:
            raise ConfigError(f"scenarios.{name}: {error}") from None
        scenarios[name] = spec

    defaults = _table("defaults", raw.get("defaults", {}))
    _unknown("defaults", defaults, {*CASE_KEYS, *MATRIX_KEYS})
    case_list = raw.get("case", [])
    if not isinstance(case_list, list) or not case_list:
        raise ConfigError("the config needs at least one [[case]] table")
    cases: list[Case] = []
    for i, case_raw in enumerate(case_list):
        case_raw = _table(f"case[{i}]", case_raw)
        _unknown(f"case[{i}]", case_raw, {"name", *CASE_KEYS, *MATRIX_KEYS})
        name = case_raw.get("name")
        if not isinstance(name, str) or not name:
            raise ConfigError(f"case[{i}].name must be a non-empty string, got {name!r}")
        where = f"case {name!r}"
        merged = {**defaults, **case_raw}
        axes = []
        for key, (kind, default, _) in CASE_KEYS.items():
            value = merged.get(key, default)
            if isinstance(value, list):
                if not value:
                    raise ConfigError(f"{where}: {key} is an empty list")
                values = [_check_case_value(f"{where}: {key}[{j}]", key, v) for j, v in enumerate(value)]
                axes.append((key, values, True))
            else:
                if value is not None:
                    value = _check_case_value(f"{where}: {key}", key, value)
                axes.append((key, [value], False))
        mats = {k: _matrix(f"{where}: {k}", merged[k]) if k in merged else None for k in MATRIX_KEYS}
        for combo in itertools.product(*(vals for _, vals, _ in axes)):
            params = {key: v for (key, _, _), v in zip(axes, combo)}
            grid = [f"{key}={v}" for (key, _, is_grid), v in zip(axes, combo) if is_grid]
            full = f"{name}[{','.join(grid)}]" if grid else name
            cases.append(_resolve_case(full, params, mats, scenarios, robot))
    names = [c.name for c in cases]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ConfigError(f"two configurations are named {dup!r}; names must be unique")
    return SweepConfig(sweep, robot, scenarios, tuple(cases), text)


def fill_filter_defaults(params: dict) -> dict:
    """Fill the case keys whose default depends on the filter (those left None)."""
    windowed = params["filter"] in ("window", "adaptive")
    if params["prior_force_sigma_mN"] is None:
        params["prior_force_sigma_mN"] = 200.0 if windowed else 50.0
    if params["iterations"] is None:
        params["iterations"] = 2 if windowed else 3
    if params["window"] is None:
        params["window"] = 100 if params["filter"] == "adaptive" else 50
    return params


def _resolve_case(name, params, mats, scenarios, robot) -> Case:
    where = f"case {name!r}"
    if params["scenario"] not in PRESET_SCENARIOS and params["scenario"] not in scenarios:
        raise ConfigError(f"{where}: scenario {params['scenario']!r} is neither a built-in "
                          f"({', '.join(PRESET_SCENARIOS)}) nor defined under [scenarios]")
    fill_filter_defaults(params)
    m = 3 + _num_tendons(robot)
    sensor = mats["sensor_covariance"]
    if sensor is not None and len(sensor) != m:
        raise ConfigError(f"{where}: sensor_covariance must be {m}x{m} for this robot, got {len(sensor)}x{len(sensor)}")
    Sigma_F = mats["Sigma_F"]
    if Sigma_F is not None and len(Sigma_F) != 2:
        raise ConfigError(f"{where}: Sigma_F must be 2x2")
    return Case(name, params, sensor, Sigma_F)


def load_config(path: str | None, *, trials=None, seed=None) -> SweepConfig:
    """Read and validate CONFIG (or the built-in default when `path` is None)."""
    if path is None:
        return parse_config(default_config_text(), source="built-in default", trials=trials, seed=seed)
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"cannot read config {path!r}: {getattr(error, 'strerror', None) or error}") from None
    return parse_config(text, source=path, trials=trials, seed=seed)


# --- building the objects a case describes -------------------------------------------------


def _num_tendons(robot: dict) -> int:
    return len(robot["tendon_terminations"]) if "tendon_terminations" in robot else 2


def _build_robot(robot: dict):
    from ..mechanics import PlanarTendonRobot

    kwargs = dict(robot)
    if "tendon_terminations" in kwargs:
        kwargs["tendon_terminations"] = tuple(kwargs["tendon_terminations"])
    try:
        return PlanarTendonRobot(**kwargs)
    except (ValueError, TypeError) as error:
        raise ConfigError(f"robot: {error}") from None


def build_robot(config: SweepConfig):
    return _build_robot(config.robot)


def build_scenario(name: str, spec: dict | None, num_tendons: int):
    from ..simulation import paper_test1, paper_test2, scenario_from_spec

    if name == "test1" and spec is None:
        return paper_test1()
    if name == "test2" and spec is None:
        return paper_test2()
    return scenario_from_spec({"name": name, **spec}, num_tendons=num_tendons)


def case_scenario(config: SweepConfig, case: Case, num_tendons: int):
    name = case.params["scenario"]
    return build_scenario(name, config.scenarios.get(name), num_tendons)


def sensor_covariance(case: Case, num_tendons: int) -> np.ndarray:
    """The raw-measurement covariance Q (SI)."""
    if case.sensor_covariance is not None:
        return np.asarray(case.sensor_covariance, dtype=float)
    p = case.params
    sig = [p["position_sigma_mm"] * 1e-3] * 2 + [math.radians(p["angle_sigma_deg"])]
    sig += [p["tau_sigma_mNm"] * 1e-3] * num_tendons
    return np.diag(np.square(sig))


def build_filter(case: Case, Q_filter: np.ndarray):
    """The filter a case names, told the measurement covariance `Q_filter`."""
    import jax.numpy as jnp

    from .. import estimation as est

    p = case.params
    n = Q_filter.shape[0] - 3
    Q = jnp.asarray(Q_filter)
    P_F0 = jnp.eye(2) * (p["prior_force_sigma_mN"] * 1e-3) ** 2
    if p["filter"] == "paper":
        Sigma_F = (jnp.asarray(case.Sigma_F) if case.Sigma_F is not None
                   else jnp.eye(2) * p["Sigma_F_mN2"] * 1e-6)
        return est.PaperEKF(Q, Sigma_F)
    if p["filter"] == "window":
        return est.SlidingWindowMAP(Q, window=p["window"], P_F0=P_F0, iterations=p["iterations"])
    if p["filter"] == "adaptive":
        return est.AdaptiveWindowMAP(Q, max_window=p["window"], threshold=p["change_threshold"],
                                     P_F0=P_F0, iterations=p["iterations"])
    W_tau = jnp.eye(n) * (p["process_tau_sigma_mNm"] * 1e-3) ** 2
    W_F = jnp.eye(2) * (p["process_force_sigma_mN"] * 1e-3) ** 2
    if p["filter"] == "recursive":
        return est.RecursiveEKF(Q, W_tau, W_F, P_F0=P_F0, jump_window=p["jump_window"],
                                jump_threshold=p["jump_threshold"])
    if p["filter"] == "iterated":
        return est.IteratedEKF(Q, W_tau, W_F, P_F0=P_F0, iterations=p["iterations"])
    return est.UnscentedKF(Q, W_tau, W_F, P_F0=P_F0)


# --- `contforce estimate`: one filter on recorded data ----------------------------------------

ESTIMATE_KEYS = [k for k in CASE_KEYS if k not in ("scenario", "converge_threshold_mN")]


@dataclasses.dataclass(frozen=True)
class EstimateConfig:
    robot: dict
    case: Case  # the filter and noise keys (scenario unused)
    source: str


def parse_estimate_config(text: str | None, *, source: str = "config", filter: str | None = None) -> EstimateConfig:
    """Parse `[robot]` and `[estimate]` (the filter and noise keys of a sweep case; no
    grids) for `contforce estimate`; `filter` overrides `[estimate] filter`."""
    raw = {}
    if text is not None:
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as error:
            raise ConfigError(f"{source}: not valid TOML: {error}") from None
    _unknown("", raw, {"robot", "estimate"})
    robot_raw = _table("robot", raw.get("robot", {}))
    _unknown("robot", robot_raw, ROBOT_KEYS)
    robot = {}
    for key, (kind, default, _) in ROBOT_KEYS.items():
        if key in robot_raw:
            robot[key] = _check_type(f"robot.{key}", robot_raw[key], kind)
        elif default is not None:
            robot[key] = default
    _build_robot(robot)
    est = _table("estimate", raw.get("estimate", {}))
    _unknown("estimate", est, {*ESTIMATE_KEYS, *MATRIX_KEYS})
    if filter is not None:
        est["filter"] = filter
    params = {}
    for key in CASE_KEYS:
        value = est.get(key, CASE_KEYS[key][1]) if key in ESTIMATE_KEYS else CASE_KEYS[key][1]
        if isinstance(value, list):
            raise ConfigError(f"estimate.{key}: a single value is needed here, got a list")
        params[key] = None if value is None else _check_case_value(
            "--filter" if key == "filter" and filter is not None else f"estimate.{key}", key, value)
    mats = {k: _matrix(f"estimate.{k}", est[k]) if k in est else None for k in MATRIX_KEYS}
    case = _resolve_case("estimate", params, mats, {}, robot)
    return EstimateConfig(robot, case, text or "")
