"""The models and filters a config can name, with their keys.

A **model entry** says how a config's `[robot]` table builds a model: its keys
(type, default, meaning; the defaults read from the constructor's signature), the
sensor σ keys of a case and how they make the sensor covariance Q, and its built-in
scenarios. `[robot] model = "planar"` (the default) is `cf.PlanarTendonRobot`; a new
robot model registers one entry (`register_model`) and every command can run it.

A **filter entry** maps a case's filter keys to the filter class's fields; the keys
whose default is the class's own (the prior, the iterations, the window, the
thresholds) read it from the class, so the config and the class cannot disagree.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ._config import ConfigError, check_type, reject_unknown
from .filters import ENTRIES

MN, MNM = 1e-3, 1e-3


# --- models ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ModelEntry:
    """How the commands build and measure one kind of model.

    - `name`: the `[robot] model` value.
    - `build(keys) -> model`: the model from the validated `[robot]` keys (SI).
    - `keys`: the `[robot]` keys, `{key: (type, default or None, meaning)}`.
    - `sensor_keys`: a case's sensor σ keys, `{key: (type, default, meaning)}`.
    - `sensor_sigmas(values, model) -> σ`: one σ per tangent component of the
      measurement (SI), from the sensor keys' values; None if the model has no σ
      keys (then a case gives `sensor_covariance`).
    - `process_key`: `(key, SI per unit, default, meaning)` of the case key that sets
      the filters' actuator random-walk σ per step (in the actuators' own units).
    - `scenarios`: built-in scenarios, `{name: (model) -> cf.Scenario}`.
    - `study`: what `contforce sensors` needs beyond those: `actuation` (the
      config's name, unit and SI factor of an actuator value, as in `tau_mNm`),
      the defaults of the studied `configuration`, the two-actuator workspace
      `grid` ranges and `grid_points`, the `allocation` configurations (config
      units), `mc_scenario`, `mc_trials` and `draw(model, τ, F, B, mm per mN,
      label) -> (figure, axes)`, the robot with the force bound B at its load.
    - `log_limits(model) -> {column: (limit, mistake)}`: the largest plausible |value|
      of a log column (SI) and the unit mistake a larger one suggests, which
      `contforce estimate` checks before any work; None: no such checks.
    """

    name: str
    build: Callable[[dict], Any]
    keys: Mapping[str, tuple[type, Any, str]] = dataclasses.field(default_factory=dict)
    sensor_keys: Mapping[str, tuple[type, Any, str]] = dataclasses.field(default_factory=dict)
    sensor_sigmas: Callable[[dict, Any], np.ndarray] | None = None
    process_key: tuple[str, float, float, str] = (
        "process_tau_sigma_mNm", 1e-3, 0.5, "recursive/iterated/unscented: τ random-walk σ per step (mN m)")
    scenarios: Mapping[str, Callable[[Any], Any]] = dataclasses.field(default_factory=dict)
    study: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    log_limits: Callable[[Any], Mapping[str, tuple[float, str]]] | None = None

    @property
    def scenario_actuation(self) -> str:
        """The actuation's key in a `[scenarios]` table, its unit in its name: the
        study's actuation (`tau_mNm`, `tension_N`), else tendon moments in mN m."""
        name, unit, _ = self.study.get("actuation", ("tau", "mNm", 1e-3))
        return f"{name}_{unit}"


MODELS: dict[str, ModelEntry] = {}


def register_model(entry: ModelEntry) -> ModelEntry:
    """Make a model available to every command as `[robot] model = entry.name`."""
    MODELS[entry.name] = entry
    return entry


def signature_defaults(cls, meanings: Mapping[str, tuple[type, str]]) -> dict[str, tuple[type, Any, str]]:
    """Config keys `{name: (type, default, meaning)}` for constructor arguments of
    `cls`, each default read from its signature."""
    params = inspect.signature(cls.__init__).parameters
    out = {}
    for name, (kind, meaning) in meanings.items():
        default = params[name].default
        out[name] = (kind, None if default is inspect.Parameter.empty else default, meaning)
    return out


def model_entry(name: str, where: str = "robot.model") -> ModelEntry:
    """The entry of a model name, or a `ConfigError` naming the known ones."""
    if "planar" not in MODELS:
        from .models import planar_entry, spatial_entry

        register_model(planar_entry())
        register_model(spatial_entry())
    if name not in MODELS:
        raise ConfigError(f"{where} must be one of {', '.join(sorted(MODELS))}, got {name!r}")
    return MODELS[name]


def parse_robot(raw: Mapping, where: str = "robot") -> dict:
    """Validate a `[robot]` table: `model` (default "planar") and that model's keys
    (their defaults filled). The model is built once here, so a bad value is reported
    naming its field before any work."""
    raw = dict(raw)
    name = check_type(f"{where}.model", raw.pop("model", "planar"), str)
    entry = model_entry(name, f"{where}.model")
    reject_unknown(where, raw, {"model", *entry.keys})
    robot = {"model": name} if name != "planar" else {}
    for key, (kind, default, _) in entry.keys.items():
        if key in raw:
            robot[key] = check_type(f"{where}.{key}", raw[key], kind)
        elif default is not None:
            robot[key] = default
    build_model(robot, where)
    return robot


def build_model(robot: Mapping, where: str = "robot"):
    """The model a validated `[robot]` dict describes."""
    values = dict(robot)
    entry = model_entry(values.pop("model", "planar"), f"{where}.model")
    try:
        return entry.build(values)
    except (ValueError, TypeError) as error:
        raise ConfigError(f"{where}: {error}") from None


def sensor_keys(robot: Mapping) -> dict:
    """The sensor σ case keys of the model a `[robot]` dict names."""
    return dict(model_entry(robot.get("model", "planar")).sensor_keys)


def process_keys(robot: Mapping) -> dict:
    """The actuator random-walk case key of the model a `[robot]` dict names."""
    key, _, default, meaning = model_entry(robot.get("model", "planar")).process_key
    return {key: (float, default, meaning)}


def _process_sigma(params: Mapping) -> float:
    """The actuator random-walk σ per step (SI) from a case's keys: its model's
    `process_key` (the one of the registered keys the case holds)."""
    model_entry("planar")  # the built-in entries registered
    for entry in MODELS.values():
        key, scale = entry.process_key[:2]
        if key in params:
            return params[key] * scale
    raise KeyError("the case has no actuator random-walk key")


def sensor_covariance(robot: Mapping, params: Mapping, matrix, model) -> np.ndarray:
    """The raw-measurement covariance Q (SI): the case's `sensor_covariance` matrix if
    given, else diag(σ²) from the model's sensor keys."""
    if matrix is not None:
        return np.asarray(matrix, dtype=float)
    entry = model_entry(robot.get("model", "planar"))
    if entry.sensor_sigmas is None:
        raise ConfigError(f"model {entry.name!r} has no sensor σ keys: give sensor_covariance")
    return np.diag(np.square(entry.sensor_sigmas(params, model)))


# --- filters --------------------------------------------------------------------------------


def class_default(cls, name: str):
    """The default of field `name` of an equinox/dataclass filter class (or of the
    constructor argument `name`, where it is a convenience rather than a field)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:  # pragma: no cover
                return f.default_factory()
    parameter = inspect.signature(cls.__init__).parameters.get(name)
    if parameter is not None and parameter.default is not inspect.Parameter.empty:
        return parameter.default
    raise KeyError(f"{cls.__name__} has no default for {name!r}")


FILTERS = tuple(ENTRIES)


#: The filter keys of a case: type, default (None: the filter class's own, or unused by
#: this filter), meaning.
FILTER_KEYS: dict[str, tuple[type, Any, str]] = {
    "Sigma_F_mN2": (float, 100.0, "paper filter: input force variance per axis (mN²)"),
    "process_force_sigma_mN": (float, 2.0, "recursive/iterated/unscented: force random-walk σ per step (mN); may be 0"),
    "jump_window": (int, None, "recursive: candidate force-jump times in its jump test, in steps (default 0: no test)"),
    "jump_threshold": (float, None, "recursive: χ²_d threshold of the jump test (default: exceeded with probability e⁻⁸ without a jump; 16 for a 2-D force, 18.6 for a 3-D one)"),
    "prior_force_sigma_mN": (float, None, "force prior σ per axis (mN); default 50, window and adaptive 200"),
    "window": (int, None, "window: steps in the sliding window (default 50); adaptive: steps buffered (default 100)"),
    "change_threshold": (float, None, "adaptive: χ²_d threshold of the change-point test (default: exceeded with probability e⁻⁸ without a change; 16 for a 2-D force, 18.6 for a 3-D one)"),
    "iterations": (int, None, "iterated: Gauss–Newton iterations per step (default 3); window, adaptive: per step (default 2)"),
    "relinearize": (int, None, "window, adaptive: keep each step's linearisation and re-linearise the newest and this "
                    "many more per iteration (default: the whole window)"),
}


def fill_filter_defaults(params: dict) -> dict:
    """Fill the filter keys left None with the named filter class's defaults (None
    where the filter has no such field)."""
    from contforce import estimation as est

    entry = ENTRIES[params["filter"]]
    for key, (field, convert, *owner) in entry.defaults.items():
        if params.get(key) is None:
            default = class_default(getattr(est, owner[0]) if owner else entry.cls(), field)
            params[key] = None if default is None else convert(default)  # None: the class decides (a threshold by d)
    return params


def build_filter(params: Mapping, Q_filter: np.ndarray, model, Sigma_F=None):
    """The filter a case's (filled) keys name, told the measurement covariance
    `Q_filter`, sized for `model`; `Sigma_F` (N², d×d) overrides `Sigma_F_mN2`."""
    import jax.numpy as jnp

    return ENTRIES[params["filter"]].build(params, jnp.asarray(Q_filter), model, Sigma_F, _process_sigma)
