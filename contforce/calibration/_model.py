"""A calibrated rig as a force-sensing model."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..core import AbstractForceModel, Linearization, Prediction
from ._parameters import Setup


class AbstractSetupModel(AbstractForceModel):
    """A force-sensing model built on a `Setup`: its actuators and output space are
    the setup's model's (the output in the sensor's frame)."""

    setup: eqx.AbstractVar[Setup]

    @property
    def num_actuators(self) -> int:
        return self.setup.model.num_actuators

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return self.setup.model.actuator_names

    @property
    def output_space(self):
        return self.setup.model.output_space


class SetupModel(AbstractSetupModel):
    r"""A `Setup` as a force-sensing model (`cf.AbstractForceModel`): the actuation is
    the *measured* one (the tendons carry the tension scale times it), the output is
    in the *sensor's* frame, the load in the base frame. Every filter, bound and
    Monte Carlo of contforce runs on it, so a calibrated rig's log is filtered as it
    was recorded. `linearize` is the model's own, mapped: $J_s = T J\,\mathrm{diag}(s)$,
    $C_s = T C$ with T the tangent map of `Setup.to_sensor`."""

    setup: Setup

    @property
    def load_dim(self) -> int:
        return self.setup.model.load_dim

    @property
    def load_names(self) -> tuple[str, ...]:
        return self.setup.model.load_names

    def predict(self, actuation, load):
        s = self.setup
        pred = s.model.predict(s.tension_scale * jnp.asarray(actuation, dtype=float), load)
        return Prediction(s.to_sensor(pred.value), pred.result)

    def linearize(self, actuation, load):
        s = self.setup
        lin = s.model.linearize(s.tension_scale * jnp.asarray(actuation, dtype=float), load)
        space = self.output_space
        value = s.to_sensor(lin.value)
        T = jax.jacfwd(lambda v: space.residual(s.to_sensor(space.retract(lin.value, v)), value))(
            jnp.zeros(space.dim, value.dtype))
        return Linearization(value, T @ lin.J * s.tension_scale[None, :], T @ lin.C, lin.result)
