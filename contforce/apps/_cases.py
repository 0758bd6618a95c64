"""A *case*: the filter and sensor keys that one run of a filter needs (a row of a
sweep, the `[estimate]` table of `contforce estimate`, the Monte Carlo of
`contforce sensors`), checked against the model it runs on."""

from __future__ import annotations

import dataclasses
from typing import Any

from ._config import ConfigError, check_type
from ._registry import FILTER_KEYS, FILTERS, fill_filter_defaults, model_entry, process_keys, sensor_keys
from ._uncertainty import CASE_KEYS as UNCERTAINTY_CASE_KEYS, TREATMENTS

#: Matrix-valued case keys (SI), which override the σ keys when given.
MATRIX_KEYS = {
    "sensor_covariance": "raw-measurement covariance Q (SI), in the measurement's tangent space (for the "
                         "planar robot m², rad², (N m)², (3+n)×(3+n))",
    "Sigma_F": "paper filter input force covariance (N²), d×d",
}
POSITIVE = {"average", "window", "iterations", "position_sigma_mm", "angle_sigma_deg",
            "tau_sigma_mNm", "Sigma_F_mN2", "change_threshold", "jump_threshold", "process_tau_sigma_mNm",
            "prior_force_sigma_mN", "converge_threshold_mN", "orientation_sigma_deg", "tension_sigma_N",
            "process_tension_sigma_mN"}


def case_keys(robot: dict) -> dict[str, tuple[type, Any, str]]:
    """The scalar case keys for a `[robot]` (its model's sensor keys among them): type,
    default (None: the filter's own default), meaning. A list value expands into a grid
    in a sweep."""
    entry = model_entry(robot.get("model", "planar"))
    builtin = ", ".join(repr(s) for s in entry.scenarios)
    return {
        "scenario": (str, next(iter(entry.scenarios), None),
                     f"{builtin or 'no built-in scenario'} or a [scenarios] table name"),
        "filter": (str, "paper", "one of " + ", ".join(FILTERS)),
        "average": (int, 1, "raw measurements averaged per step (the filter is told Q/average)"),
        **sensor_keys(robot),
        "Sigma_F_mN2": FILTER_KEYS["Sigma_F_mN2"],
        **process_keys(robot),
        **{k: v for k, v in FILTER_KEYS.items() if k != "Sigma_F_mN2"},
        **UNCERTAINTY_CASE_KEYS,
        "converge_threshold_mN": (float, 5.0, "|error| below which a trial counts as converged (mN)"),
    }


@dataclasses.dataclass(frozen=True)
class Case:
    """One configuration (a row of summary.csv), every key resolved."""

    name: str
    params: dict  # the resolved scalar keys, in case-key order
    sensor_covariance: list | None
    Sigma_F: list | None


def check_case_value(where: str, key: str, value, keys: dict):
    """One case key's value checked (type, sign, filter name)."""
    kind = keys[key][0]
    value = check_type(where, value, kind)
    if key in POSITIVE and value <= 0:
        raise ConfigError(f"{where} must be positive, got {value!r}")
    if key == "parameters" and value not in TREATMENTS:
        raise ConfigError(f"{where} must be one of {', '.join(TREATMENTS)}, got {value!r}")
    if key in ("jump_window", "process_force_sigma_mN", "parameter_walk") and value < 0:
        raise ConfigError(f"{where} must be zero or positive, got {value!r}")
    if key == "filter" and value not in FILTERS:
        raise ConfigError(f"{where} must be one of {', '.join(FILTERS)}, got {value!r}")
    return value


def resolve_case(name, params, mats, scenarios, robot, model) -> Case:
    """A case's keys checked against its model and filled with the filter's defaults."""
    where = f"case {name!r}"
    entry = model_entry(robot.get("model", "planar"))
    scenario = params.get("scenario")
    if scenario is not None and scenario not in entry.scenarios and scenario not in scenarios:
        raise ConfigError(f"{where}: scenario {scenario!r} is neither a built-in "
                          f"({', '.join(entry.scenarios) or 'none for this model'}) nor defined under [scenarios]")
    fill_filter_defaults(params)
    k = params.get("relinearize")
    if k is not None:
        if params["filter"] not in ("window", "adaptive"):
            raise ConfigError(f"{where}: relinearize applies to the window and adaptive filters, "
                              f"not {params['filter']!r}")
        from contforce.estimation import check_relinearize  # the filters' own rule

        try:
            check_relinearize(where, k, params["window"])
        except ValueError as e:
            raise ConfigError(str(e)) from None
    m, d = model.measurement_space.dim, model.load_dim
    sensor = mats["sensor_covariance"]
    if sensor is not None and len(sensor) != m:
        raise ConfigError(f"{where}: sensor_covariance must be {m}x{m} for this robot, got {len(sensor)}x{len(sensor)}")
    if sensor is None and entry.sensor_sigmas is None:
        raise ConfigError(f"{where}: sensor_covariance is required for model {entry.name!r}")
    Sigma_F = mats["Sigma_F"]
    if Sigma_F is not None and len(Sigma_F) != d:
        raise ConfigError(f"{where}: Sigma_F must be {d}x{d}")
    return Case(name, params, sensor, Sigma_F)
