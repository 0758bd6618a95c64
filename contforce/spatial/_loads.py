"""What the force-sensing layer estimates on the spatial robot: the load strategies.

A load maps the estimated load vector (its `dim` components, SI) to the loads of one
solve: a tip force and moment (world frame) and point forces at static arc lengths.
Each is a small final module; the robot holds one (`SpatialTendonRobot.load`).
"""

from __future__ import annotations

import abc
import math
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ..core import concrete


class AbstractLoad(eqx.Module):
    """A load the filters estimate (see the module docstring)."""

    name: ClassVar[str]

    @property
    @abc.abstractmethod
    def dim(self) -> int:
        """The number of components of the load vector."""

    @property
    @abc.abstractmethod
    def names(self) -> tuple[str, ...]:
        """The components' names."""

    @abc.abstractmethod
    def apply(self, load: Array) -> tuple[Array, Array, tuple[tuple[float, Array], ...]]:
        """`(force, moment, point_forces)` of the load vector: the tip force (3,) and
        moment (3,) (world) and `(arc length, force (3,))` pairs."""

    def arc_lengths(self) -> tuple[float, ...]:
        """The static arc lengths (m) at which the load acts, other than the tip."""
        return ()


def _zero(load):
    return jnp.zeros(3, dtype=load.dtype)


class TipForce(AbstractLoad):
    """A force at the tip, [Fx, Fy, Fz] (N, world)."""

    name: ClassVar[str] = "force"

    @property
    def dim(self) -> int:
        return 3

    @property
    def names(self) -> tuple[str, ...]:
        return ("Fx", "Fy", "Fz")

    def apply(self, load):
        return load, _zero(load), ()


class TipWrench(AbstractLoad):
    """A force and a moment at the tip, [Fx, Fy, Fz, Mx, My, Mz] (N, N m, world)."""

    name: ClassVar[str] = "wrench"

    @property
    def dim(self) -> int:
        return 6

    @property
    def names(self) -> tuple[str, ...]:
        return ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

    def apply(self, load):
        return load[:3], load[3:], ()


class PointForce(AbstractLoad):
    """A force (N, world) on the centreline at the arc length `at` (m, static)."""

    at: float = eqx.field(static=True)
    name: ClassVar[str] = "point"

    @property
    def dim(self) -> int:
        return 3

    @property
    def names(self) -> tuple[str, ...]:
        return ("Fx", "Fy", "Fz")

    def apply(self, load):
        zero = _zero(load)
        return zero, zero, ((self.at, load),)

    def arc_lengths(self):
        return (self.at,)


class CandidatePointForce(AbstractLoad):
    """A point force at one of the candidate arc lengths `at` (m, static): the one at
    `index` (traced). Models that differ only in `index` share one compiled program,
    so the candidates (the discs a weight may hang from) vmap as one."""

    at: tuple[float, ...] = eqx.field(static=True)
    index: Int[Array, ""]
    name: ClassVar[str] = "point"

    def __init__(self, at, index: ArrayLike = 0):
        self.at = tuple(float(s) for s in at)
        self.index = jnp.asarray(index)

    def __check_init__(self):
        if not self.at:
            raise ValueError("CandidatePointForce: at must list at least one candidate arc length")

    @property
    def dim(self) -> int:
        return 3

    @property
    def names(self) -> tuple[str, ...]:
        return ("Fx", "Fy", "Fz")

    def apply(self, load):
        zero = _zero(load)
        return zero, zero, tuple((s, jnp.where(self.index == k, load, zero)) for k, s in enumerate(self.at))

    def arc_lengths(self):
        return self.at


class KnownDirection(AbstractLoad):
    """A force of known direction (a unit vector, world) and unknown magnitude (N, one
    component): `force` (a `TipForce`, `PointForce` or `CandidatePointForce`) along
    `direction`."""

    force: TipForce | PointForce | CandidatePointForce
    direction: Float[Array, "3"]

    def __init__(self, force, direction: ArrayLike):
        if not isinstance(force, (TipForce, PointForce, CandidatePointForce)):
            raise ValueError("a load direction applies to a force (TipForce, PointForce or "
                             f"CandidatePointForce), not {type(force).__name__}")
        direction = jnp.asarray(direction, dtype=float)
        if direction.shape != (3,):
            raise ValueError(f"load_direction must have shape (3,) (world), got shape {direction.shape}")
        arr = concrete(direction)
        if arr is not None:
            norm = float(np.linalg.norm(arr))
            if not math.isfinite(norm) or norm == 0:
                raise ValueError(f"load_direction must be a finite non-zero vector, got {arr.tolist()}")
        self.force = force
        self.direction = direction / jnp.linalg.norm(direction)

    @property
    def name(self) -> str:  # type: ignore[override]
        return self.force.name

    @property
    def dim(self) -> int:
        return 1

    @property
    def names(self) -> tuple[str, ...]:
        return ("F",)

    def apply(self, load):
        return self.force.apply(load[0] * self.direction.astype(load.dtype))

    def arc_lengths(self):
        return self.force.arc_lengths()


def make_load(load: str | AbstractLoad, at=None, direction=None, index: ArrayLike = 0) -> AbstractLoad:
    """The load strategy of the constructor's keywords: `load` one of "force",
    "wrench", "point" (with `at` an arc length, or a tuple of candidates and their
    `index`), or an `AbstractLoad` itself; with `direction`, that force of known
    direction. Arc lengths are not checked here (the robot checks them)."""
    if isinstance(load, AbstractLoad):
        if at is not None or direction is not None:
            raise ValueError("give load_at and load_direction inside a load object, not beside it")
        return load
    names = ("force", "wrench", "point")
    if load not in names:
        raise ValueError(f"load must be one of {names} (or a load object such as "
                         f"cf.spatial.TipForce()), got {load!r}")
    if (load == "point") != (at is not None):
        raise ValueError("load_at (m) is given exactly when load='point'")
    if load == "force":
        base = TipForce()
    elif load == "wrench":
        if direction is not None:
            raise ValueError("a load direction applies to a force (load='force' or 'point'), not a wrench")
        return TipWrench()
    elif isinstance(at, (list, tuple, np.ndarray)):
        base = CandidatePointForce(tuple(at), index)
    else:
        base = PointForce(float(at))
    return base if direction is None else KnownDirection(base, direction)
