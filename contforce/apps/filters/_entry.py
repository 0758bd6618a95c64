"""A filter entry: how a case's filter keys make one filter."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

MN = 1e-3


@dataclasses.dataclass(frozen=True)
class FilterEntry:
    """How the commands build one kind of filter.

    - `name`: the case's `filter` value.
    - `cls()`: the filter class (imported on demand).
    - `defaults`: the case keys whose default is the class's own, `{key: (field,
      from the field's default to the key's value[, the class that owns the field])}`.
    - `build(params, Q, model, Sigma_F, process_sigma)`: the filter from a case's
      filled keys, told the measurement covariance Q; `process_sigma(params)` gives
      the actuator random-walk σ per step (SI).
    """

    name: str
    cls: Callable[[], type]
    defaults: Mapping[str, tuple]
    build: Callable[..., Any]


def sigma_mN(variance) -> float:
    """A per-axis variance (N², a scalar default) as a σ in mN, to 12 digits."""
    return float(f"{math.sqrt(float(variance)) / MN:.12g}")


def load_correlation(model):
    """The correlation of `model`'s load components in its default prior (a
    distributed load's smoothness along the backbone), or None: independent (every
    other load, a model without a load strategy)."""
    load = getattr(model, "load", None)
    return load.correlation() if hasattr(load, "correlation") else None


def prior(params, d, model=None):
    """The load prior P_F0: `prior_force_sigma_mN` per component, correlated as the
    model's load strategy says (a distributed load's smoothness), else independent."""
    import jax.numpy as jnp

    correlation = load_correlation(model)
    base = jnp.eye(d) if correlation is None or correlation.shape != (d, d) else jnp.asarray(correlation)
    return base * (params["prior_force_sigma_mN"] * MN) ** 2


def random_walk(params, model, process_sigma):
    """`(W_tau, W_F)` of a case: the actuator and force random walks per step."""
    import jax.numpy as jnp

    return (jnp.eye(model.num_actuators) * process_sigma(params) ** 2,
            jnp.eye(model.load_dim) * (params["process_force_sigma_mN"] * MN) ** 2)
