r"""Tendon routings of the spatial robot: where a tendon runs in the cross section.

A routing is a function of the arc length $s$ returning the tendon's body-frame
position $r(s) = [x(s), y(s), 0]$ and its first two derivatives $r'(s)$, $r''(s)$.
The routings are equinox modules, so their parameters (offsets, rates) are
differentiable like the robot's.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..core import concrete


def _check_finite(where: str, name: str, value, shape: tuple[int, ...], unit: str, positive=False):
    arr = concrete(value)
    if arr is None:
        return
    if arr.shape != shape:
        raise ValueError(f"{where}: {name} must have shape {shape} ({unit}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: {name} must be finite ({unit}), got {arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{where}: {name} must be positive ({unit}), got {arr.tolist()}")


class AbstractRouting(eqx.Module):
    """A tendon's path in the cross section: `routing(s) -> (r, r', r'')`, each of
    shape (3,) in the body frame with a zero third component."""

    @abc.abstractmethod
    def __call__(self, s: Float[Array, ""]) -> tuple[Array, Array, Array]:
        """`(r, r', r'')` at arc length `s` (m, 1, 1/m)."""

    @property
    def is_straight(self) -> bool:
        """True when r is constant (parallel to the backbone)."""
        return False


class StraightRouting(AbstractRouting):
    """A tendon parallel to the backbone at a constant body-frame offset `[x, y]` (m)."""

    offset: Float[Array, "2"]

    def __call__(self, s):
        zero = jnp.zeros((), dtype=self.offset.dtype)
        r = jnp.stack([self.offset[0], self.offset[1], zero])
        return r, jnp.zeros(3, r.dtype), jnp.zeros(3, r.dtype)

    @property
    def is_straight(self) -> bool:
        return True


class HelicalRouting(AbstractRouting):
    r"""A helix about the backbone: $r(s) = \rho\,[\cos(ks + \phi), \sin(ks + \phi), 0]$
    with radius $\rho$ = `offset` (m), `rate` $k$ (rad/m; $2\pi/k$ is the pitch) and
    `phase` $\phi$ (rad)."""

    offset: Float[Array, ""]
    phase: Float[Array, ""]
    rate: Float[Array, ""]

    def __call__(self, s):
        angle = self.rate * s + self.phase
        c, sn = jnp.cos(angle), jnp.sin(angle)
        zero = jnp.zeros_like(c)
        rho, k = self.offset, self.rate
        r = rho * jnp.stack([c, sn, zero])
        dr = rho * k * jnp.stack([-sn, c, zero])
        ddr = -rho * k**2 * jnp.stack([c, sn, zero])
        return r, dr, ddr


class FunctionRouting(AbstractRouting):
    """Any routing: `fn(s) -> (r, r', r'')`, each of shape (3,) (body frame, third
    component zero), written in JAX so that it traces."""

    fn: Callable = eqx.field(static=True)

    def __call__(self, s):
        r, dr, ddr = self.fn(s)
        return (jnp.asarray(r, dtype=float), jnp.asarray(dr, dtype=float), jnp.asarray(ddr, dtype=float))


class Tendon(eqx.Module):
    """One tendon: its routing in the cross section and where it ends.

    **Arguments:**

    - `routing`: an `AbstractRouting`, or any function `fn(s) -> (r, r', r'')` (each
        (3,), body frame).
    - `end`: the termination arc length (m), where the tendon is fixed to the rod; None
        (the default) for the tip.

    Build the common ones with `Tendon.straight(...)` and `Tendon.helical(...)`. The
    tension (N, ≥ 0) is the actuator: it is an input of the solve, not a field.
    """

    routing: AbstractRouting
    end: float | None = eqx.field(static=True)

    def __init__(self, routing: AbstractRouting | Callable, end: float | None = None):
        if not isinstance(routing, AbstractRouting):
            if not callable(routing):
                raise TypeError(f"Tendon: routing must be a routing or a function of s, got {type(routing).__name__}")
            routing = FunctionRouting(routing)
        self.routing = routing
        if end is not None:
            if isinstance(end, jax.core.Tracer):
                raise TypeError("Tendon: end must be a concrete arc length (m), not a traced value")
            end = float(end)
            if not math.isfinite(end) or end <= 0:
                raise ValueError(f"Tendon: end must be a positive finite arc length (m), got {end!r}")
        self.end = end

    @classmethod
    def straight(cls, offset: ArrayLike = (0.008, 0.0), *, angle: ArrayLike | None = None,
                 end: float | None = None) -> Tendon:
        """A tendon parallel to the backbone. `offset` is the body-frame `[x, y]` (m);
        or give a scalar radial offset and its `angle` (rad) from the body x axis."""
        if angle is not None:
            _check_finite("Tendon.straight", "offset", offset, (), "m")
            _check_finite("Tendon.straight", "angle", angle, (), "rad")
            offset = jnp.asarray(offset, dtype=float)
            angle = jnp.asarray(angle, dtype=float)
            xy = offset * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
        else:
            _check_finite("Tendon.straight", "offset", offset, (2,), "m, the body-frame [x, y]")
            xy = jnp.asarray(offset, dtype=float)
        return cls(StraightRouting(xy), end=end)

    @classmethod
    def helical(cls, offset: ArrayLike = 0.008, phase: ArrayLike = 0.0, rate: ArrayLike = 10.0, *,
                end: float | None = None) -> Tendon:
        """A helical tendon, `r = offset (cos(rate s + phase), sin(rate s + phase), 0)`:
        `offset` (m), `phase` (rad), `rate` (rad/m)."""
        _check_finite("Tendon.helical", "offset", offset, (), "m", positive=True)
        _check_finite("Tendon.helical", "phase", phase, (), "rad")
        _check_finite("Tendon.helical", "rate", rate, (), "rad/m")
        return cls(HelicalRouting(*(jnp.asarray(x, dtype=float) for x in (offset, phase, rate))), end=end)


DEFAULT_LENGTH = 0.242  # m, the paper's backbone
DEFAULT_OFFSET = 0.008  # m


def default_tendons(offset: float = DEFAULT_OFFSET) -> tuple[Tendon, ...]:
    """Four straight tendons at `offset` (m) and 0°, 90°, 180°, 270°, ending at the tip."""
    return tuple(Tendon.straight(offset, angle=k * math.pi / 2) for k in range(4))


def two_segment_tendons(length: float = DEFAULT_LENGTH, offset: float = DEFAULT_OFFSET) -> tuple[Tendon, ...]:
    """The two-segment robot: three tendons at 0°, 120°, 240° ending at L/2 and
    three at 60°, 180°, 300° ending at L."""
    first = [Tendon.straight(offset, angle=math.radians(a), end=length / 2) for a in (0, 120, 240)]
    second = [Tendon.straight(offset, angle=math.radians(a)) for a in (60, 180, 300)]
    return (*first, *second)
