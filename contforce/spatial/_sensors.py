"""What is measured of the spatial robot besides its tensions: the sensor strategies.

A sensor says which backbone arc lengths a solve samples, what its output is (a
point of its `output_space`) and how a pose derivative maps into that space's
tangent. Each is a small final module; the robot holds one
(`SpatialTendonRobot.sensor`).
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import jaxlie

from ..core import SO3, Euclidean, ProductSpace, standard_promotion
from ..numerics import vee


class AbstractSensor(eqx.Module):
    """A sensor of the spatial robot (see the module docstring)."""

    orientation: eqx.AbstractVar[bool]
    name: ClassVar[str]

    @abc.abstractmethod
    def sample_at(self) -> tuple[float, ...] | None:
        """The backbone arc lengths a solve samples for this sensor (None: none)."""

    @abc.abstractmethod
    def positions(self, solution) -> jax.Array:
        """The measured positions of a solve, flat (3K,)."""

    @abc.abstractmethod
    def position_names(self) -> tuple[str, ...]:
        """The names of the position coordinates (3K)."""

    def output_space(self) -> ProductSpace:
        """Positions (Euclidean) and, if measured, the tip orientation (SO3)."""
        names = self.position_names()
        parts = [Euclidean(names)] if names else []
        return ProductSpace(*parts, SO3()) if self.orientation else ProductSpace(*parts)

    def value(self, solution) -> jax.Array:
        """The sensor's output of a solve: the positions, then the tip orientation as
        a wxyz quaternion if measured."""
        parts = [self.positions(solution)]
        if self.orientation:
            with standard_promotion():
                parts.append(jaxlie.SO3.from_matrix(solution.rotation).wxyz)
        return jnp.concatenate(parts)

    def tangent(self, rotation, d_positions, d_rotation):
        """A derivative (k columns) of the positions (3K, k) and the tip rotation
        (3, 3, k) in the output's tangent space: the positions, then δφ with
        δR = δφ^ R."""
        if not self.orientation:
            return d_positions
        dphi = jax.vmap(lambda W: vee(W @ rotation.T), in_axes=2, out_axes=1)(d_rotation)
        return jnp.concatenate([d_positions, dphi], axis=0)


class TipPoseSensor(AbstractSensor):
    """The tip position and, with `orientation` (default), the tip orientation."""

    orientation: bool = eqx.field(static=True)
    name: ClassVar[str] = "tip-pose"

    def __init__(self, orientation: bool = True):
        self.orientation = bool(orientation)

    def sample_at(self):
        return None

    def positions(self, solution):
        return solution.position

    def position_names(self):
        return ("x", "y", "z")


class ShapeSensor(AbstractSensor):
    """Backbone positions at the arc lengths `at` (m, static) and, with
    `orientation`, the tip orientation."""

    at: tuple[float, ...] = eqx.field(static=True)
    orientation: bool = eqx.field(static=True)
    name: ClassVar[str] = "shape"

    def __init__(self, at, orientation: bool = False):
        self.at = tuple(float(s) for s in at)
        self.orientation = bool(orientation)

    def __check_init__(self):
        if not self.at and not self.orientation:
            raise ValueError("the shape sensor must measure some positions (sensor_at) or the orientation")

    def sample_at(self):
        return self.at or None

    def positions(self, solution):
        if not self.at:
            return jnp.zeros(0, solution.rotation.dtype)
        return solution.positions.reshape(-1)

    def position_names(self):
        return tuple(f"{a}{k + 1}" for k in range(len(self.at)) for a in "xyz")
