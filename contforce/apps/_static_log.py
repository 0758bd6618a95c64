"""Static logs: measurements of a robot held still in a few configurations (the input
of `contforce calibrate`).

A CSV file with a header row, one row per measurement:

- `config`: which static configuration the row measures (any label; rows with the
  same label are repeated measurements of one configuration);
- the actuators (`T1 … Tn` in N for the spatial robot, `tau1 … taun` in N m for the
  planar robot);
- the model's outputs in the sensor's frame: the shape sensor's backbone points
  `x1, y1, z1, …, xK, yK, zK` (m) at the config's `sensor_at` (an empty cell is a
  point not seen), the tip orientation `qw, qx, qy, qz` where the sensor measures it;
  the planar robot's `x, y, theta`;
- optionally a known external load, the model's load components (`Fx, Fy, Fz` in N),
  and its arc length `load_s` (m; empty: the tip); empty load cells are no load. Every
  row of one configuration must give the same load.

Every problem is reported with its line number (the header is line 1). Values that
cannot be SI (a log in mm or mN) are refused before any work.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ._config import ConfigError
from ._io import check_row, parse_number, read_csv


class StaticLogError(ConfigError):
    """A bad static log; the message names the line and the column."""


def static_log_columns(model) -> tuple[list[str], list[str], list[str]]:
    """`(actuators, outputs, loads)`: the column names a static log of `model` uses."""
    return (list(model.actuator_names), list(model.output_space.coordinate_names),
            [*model.load_names, "load_s"])


def read_static_log(path: str | Path, model, *, load_frame: str = "base", limits=None):
    """Read a static log of `model` (see the module docstring) into a
    `cf.calibration.StaticData`, with the names of the columns it does not use.
    `limits` (`{column: (largest |value|, mistake)}`, the model entry's
    `log_limits`) refuses values that cannot be SI."""
    from contforce.calibration import StaticData

    actuators, outputs, loads = static_log_columns(model)
    name, header, rows = read_csv(path, StaticLogError, f"config, {', '.join(actuators + outputs)}")
    needed = ["config", *actuators]
    missing = [c for c in needed if c not in header]
    if missing:
        raise StaticLogError(f"{name}: missing column(s) {', '.join(map(repr, missing))} in the header (needed: "
                             f"config, {', '.join(actuators)} and the outputs {', '.join(outputs)})")
    present = [c for c in outputs if c in header]
    if not present:
        raise StaticLogError(f"{name}: no output column in the header (the model measures {', '.join(outputs)})")
    load_cols = [c for c in loads if c in header]
    if load_cols and [c for c in loads[:-1] if c not in header]:
        raise StaticLogError(f"{name}: a known load needs every component column "
                             f"({', '.join(loads[:-1])}), the header has {', '.join(load_cols)}")
    used = {"config", *actuators, *present, *load_cols}
    extra = [c for c in header if c not in used]
    col = {c: header.index(c) for c in used}
    labels, tau, out, load, load_s = [], [], [], [], []
    for line, row in enumerate(rows, start=2):
        check_row(name, line, row, header, StaticLogError)
        label = row[col["config"]].strip()
        if not label:
            raise StaticLogError(f"{name} line {line}, column 'config': empty (every row names its configuration)")
        labels.append(label)
        tau.append([_number(name, line, c, row[col[c]], empty=False) for c in actuators])
        out.append([_number(name, line, c, row[col[c]]) if c in col else math.nan for c in outputs])
        load.append([_number(name, line, c, row[col[c]]) if c in col else math.nan for c in loads[:-1]])
        load_s.append(_number(name, line, "load_s", row[col["load_s"]]) if "load_s" in col else math.nan)
    if not labels:
        raise StaticLogError(f"{name}: no data rows after the header")
    tau, out, load, load_s = map(np.asarray, (tau, out, load, load_s))
    for j, c in enumerate(outputs):
        if c in col and np.isnan(out[:, j]).all():
            raise StaticLogError(f"{name}: column {c!r} is empty in every row")
    for r in np.flatnonzero(np.isnan(out).all(axis=1)):
        raise StaticLogError(f"{name} line {r + 2}: every output cell is empty (the row measures nothing)")
    errors = model.output_space.coordinate_errors(np.where(np.isnan(out), _fill(model, out), out))
    if errors:
        r, what = errors[0]
        raise StaticLogError(f"{name} line {r + 2}: {what}")
    if limits:
        values = {**dict(zip(actuators, tau.T)), **dict(zip(outputs, out.T))}
        for c, (limit, mistake) in limits.items():
            v = values.get(c)
            if v is None or np.isnan(v).all():
                continue
            r = int(np.nanargmax(np.abs(v)))
            if abs(v[r]) > limit:
                raise StaticLogError(f"{name} line {r + 2}, column {c!r}: {v[r]!r} is beyond what the robot can reach "
                                     f"or carry (|{c}| <= {limit:.4g} SI): {mistake}")
    data_load, data_at = _config_loads(name, labels, load, load_s, bool(load_cols), float(model_length(model)))
    try:
        return StaticData(labels, tau, out, load=data_load, load_at=data_at, load_frame=load_frame), extra
    except ValueError as error:
        raise StaticLogError(f"{name}: {error}") from None


def model_length(model) -> float:
    return float(np.asarray(getattr(model, "length", np.inf)))


def _number(name, line, column, cell, *, empty=True):
    return parse_number(name, line, column, cell, StaticLogError, empty=empty)


def _fill(model, out):
    """Stand-ins for missing cells, so that the present ones can be checked (a unit
    quaternion where all four are missing)."""
    fill = np.zeros_like(out)
    start = 0
    for part in getattr(model.output_space, "parts", (model.output_space,)):
        if part.size == 4:
            fill[:, start] = 1.0
        start += part.size
    return fill


def _config_loads(name, labels, load, load_s, has_load, length):
    """One load (and arc length) per configuration, in order of first appearance;
    rows of one configuration must agree."""
    order, first = [], {}
    for i, label in enumerate(labels):
        if label not in first:
            first[label] = i
            order.append(label)
    if not has_load:
        return None, None
    loads, at = [], []
    for label in order:
        rows = [i for i, lab in enumerate(labels) if lab == label]
        i0 = rows[0]
        for i in rows[1:]:
            same = np.array_equal(np.nan_to_num(load[i], nan=0.0), np.nan_to_num(load[i0], nan=0.0)) and (
                np.isnan(load_s[i]) == np.isnan(load_s[i0])) and (np.isnan(load_s[i]) or load_s[i] == load_s[i0])
            if not same:
                raise StaticLogError(f"{name} line {i + 2}: configuration {label!r} has another load than on line "
                                     f"{i0 + 2} (every row of a configuration measures the same static load)")
        loads.append(np.nan_to_num(load[i0], nan=0.0))
        s = load_s[i0]
        if not np.isnan(s) and not (0 < s <= length * (1 + 1e-12)):
            raise StaticLogError(f"{name} line {i0 + 2}, column 'load_s': {s!r} is not an arc length in "
                                 f"(0, {length:g}] m")
        at.append(None if np.isnan(s) or math.isclose(s, length, rel_tol=1e-12) else float(s))
    return np.asarray(loads), at
