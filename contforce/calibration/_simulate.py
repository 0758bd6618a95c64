"""Simulated static calibration data: what a rig would log of a known setup."""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..core import check_covariance, raise_if_failed
from ._calibrate import _groups, predict_configs_jit
from ._data import StaticData
from ._parameters import Setup


def simulate_static(setup: Setup, actuation, Q, key: jax.Array, *, repeats: int = 1, load=None,
                    load_at: Sequence[float | None] | None = None, load_frame: str = "base") -> StaticData:
    """`repeats` noisy measurements of each of C static configurations of `setup`:
    configuration c held at the true measured actuation `actuation[c]` ((C, n); the
    tendons carry the setup's tension scale times it) under the known `load` (C, d)
    at `load_at` (see `StaticData`), each row $z = [h \\oplus v_p;\\ \\tau + v_\\tau]$
    with $v \\sim N(0, Q)$ in the measurement's tangent space, the output in the
    sensor's frame. Raises if a solve fails."""
    if not isinstance(setup, Setup):
        raise TypeError(f"simulate_static: setup must be a cf.calibration.Setup, got {type(setup).__name__}")
    model = setup.model
    actuation = np.asarray(actuation, dtype=float)
    if actuation.ndim != 2 or actuation.shape[1] != model.num_actuators:
        raise ValueError(f"simulate_static: actuation must have shape (C, {model.num_actuators}), "
                         f"got {actuation.shape}")
    if int(repeats) < 1:
        raise ValueError(f"simulate_static: repeats must be >= 1, got {repeats!r}")
    check_covariance("simulate_static: Q", Q, model.measurement_space.dim)
    C = actuation.shape[0]
    index = np.repeat(np.arange(C), int(repeats))
    template = StaticData(index, actuation[index], np.zeros((index.size, model.output_space.size)),
                          load=load, load_at=load_at, load_frame=load_frame)
    template.check(model, "simulate_static")
    values, result = predict_configs_jit(setup, _groups(model, template), jnp.asarray(actuation),
                                         jnp.asarray(template.config_loads(model.load_dim)), load_frame == "sensor")
    raise_if_failed(result)
    outputs, tensions = _noisy(setup, values, jnp.asarray(actuation), jnp.asarray(index),
                               jnp.asarray(Q, dtype=float), key)
    return StaticData(index, np.asarray(tensions), np.asarray(outputs), load=load, load_at=load_at,
                      load_frame=load_frame)


@eqx.filter_jit
def _noisy(setup, values, actuation, index, Q, key):
    """Each row's measurement: the configuration's output in the sensor frame and its
    actuation, with noise N(0, Q) in the measurement's tangent space."""
    model = setup.model
    h = jax.vmap(setup.to_sensor)(values)[index]
    k = model.output_space.dim
    v = jax.random.multivariate_normal(key, jnp.zeros(Q.shape[0]), Q, shape=(index.shape[0],))
    outputs = jax.vmap(model.output_space.retract)(h, v[:, :k])
    return outputs, actuation[index] + v[:, k:]
