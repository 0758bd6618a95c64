"""What the force-sensing layer estimates on the spatial robot: the load strategies.

A load maps the estimated load vector (its `dim` components, SI) to the loads of one
solve: a tip force and moment (world frame), point forces at static arc lengths and
a force density along the backbone. Each is a small final module; the robot holds
one (`SpatialTendonRobot.load`).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import jax.scipy.special as jsp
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

    def density(self, load: Array) -> ForceDensity | None:
        """The force density along the backbone of the load vector (None: none)."""
        return None

    def correlation(self) -> np.ndarray | None:
        """The correlation between the load's components in the filters' default prior
        (None: independent)."""
        return None


class ForceDensity(eqx.Module):
    r"""A force per unit length along the backbone on a Gaussian basis (N/m, world):

    $$f(s) = \sum_k c_k \exp\!\big(-(s - \mu_k)^2 / 2w^2\big),$$

    `centres` μ_k (m, static), `width` w (m, static), `coefficients` c_k (K, 3). Pass it
    to `SpatialTendonRobot.solve(..., density=...)`; it acts on top of the robot's own
    weight and `distributed_force`. The integration resolves it where w is not much
    smaller than a piece's step (the default 24 steps: w ≳ L/24)."""

    centres: tuple[float, ...] = eqx.field(static=True)
    width: float = eqx.field(static=True)
    coefficients: Float[Array, "K 3"]

    def __check_init__(self):
        if not self.centres:
            raise ValueError("ForceDensity: centres must list at least one arc length")
        if not (math.isfinite(self.width) and self.width > 0):
            raise ValueError(f"ForceDensity: width must be a positive length (m), got {self.width!r}")
        if jnp.shape(self.coefficients) != (len(self.centres), 3):
            raise ValueError(f"ForceDensity: coefficients must have shape ({len(self.centres)}, 3) (N/m, world), "
                             f"got shape {jnp.shape(self.coefficients)}")

    def basis(self, s):
        """φ_k(s) (K,) at one arc length (or (…, K) at several)."""
        s = jnp.asarray(s)
        mu = jnp.asarray(self.centres, dtype=jnp.result_type(s, float)).reshape((1,) * s.ndim + (-1,))
        return jnp.exp(-0.5 * ((s[..., None] - mu) / self.width) ** 2)

    def at(self, s):
        """f(s) (3,) (N/m, world); (…, 3) at several arc lengths."""
        return self.basis(s) @ self.coefficients

    def integral(self, a, b):
        """∫_a^b f ds (3,) (N), exactly."""
        mu = jnp.asarray(self.centres, dtype=self.coefficients.dtype)
        z = jnp.sqrt(2.0) * self.width
        weights = self.width * jnp.sqrt(jnp.pi / 2) * (jsp.erf((b - mu) / z) - jsp.erf((a - mu) / z))
        return weights @ self.coefficients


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


class DistributedForce(AbstractLoad):
    r"""A force density along the backbone on a Gaussian basis (`ForceDensity`): the
    load vector is its coefficients, [f1x, f1y, f1z, f2x, …] (N/m, world), one triple
    per centre. `centres` (m); `width` (m) default the smallest spacing of the
    centres.

    The coefficients' Gaussian prior (the filters' `P_F0`, `prior(sigma)`) is σ² per
    component with a correlation $\exp(-(\mu_i - \mu_j)^2 / 2\ell^2)$ between centres,
    ℓ = `correlation_length` (m, default `width`): the profile's smoothness along the
    backbone."""

    centres: tuple[float, ...] = eqx.field(static=True)
    width: float = eqx.field(static=True)
    correlation_length: float = eqx.field(static=True)
    name: ClassVar[str] = "distributed"

    def __init__(self, centres: Sequence[float], width: float | None = None, correlation_length: float | None = None):
        self.centres = tuple(float(c) for c in centres)
        if width is None:
            spacing = np.diff(sorted(self.centres))
            width = float(np.min(spacing)) if len(spacing) else 0.0
        self.width = float(width)
        self.correlation_length = self.width if correlation_length is None else float(correlation_length)

    def __check_init__(self):
        ForceDensity(self.centres, self.width, jnp.zeros((len(self.centres), 3)))  # the same checks
        if not (math.isfinite(self.correlation_length) and self.correlation_length > 0):
            raise ValueError(f"DistributedForce: correlation_length must be a positive length (m), "
                             f"got {self.correlation_length!r}")

    @property
    def dim(self) -> int:
        return 3 * len(self.centres)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"f{k + 1}{axis}" for k in range(len(self.centres)) for axis in "xyz")

    def apply(self, load):
        zero = _zero(load)
        return zero, zero, ()

    def density(self, load):
        return ForceDensity(self.centres, self.width, jnp.reshape(load, (len(self.centres), 3)))

    def correlation(self) -> np.ndarray:
        """The prior's correlation between the coefficients (3K, 3K)."""
        mu = np.asarray(self.centres)
        return np.kron(np.exp(-0.5 * ((mu[:, None] - mu[None, :]) / self.correlation_length) ** 2), np.eye(3))

    def prior(self, sigma: float) -> np.ndarray:
        """The coefficients' prior covariance (3K, 3K), σ (N/m) per component."""
        return float(sigma) ** 2 * self.correlation()

    def profile(self, load: ArrayLike, s: ArrayLike, covariance: ArrayLike | None = None):
        """The density f(s) (…, 3) (N/m) of a load vector at the arc lengths `s`; with
        the load's `covariance` (3K, 3K) also each component's σ there (…, 3)."""
        d = self.density(jnp.asarray(load, dtype=float))
        f = d.at(jnp.asarray(s, dtype=float))
        if covariance is None:
            return f
        phi = d.basis(jnp.asarray(s, dtype=float))
        B = jnp.einsum("...k,ij->...ikj", phi, jnp.eye(3)).reshape(phi.shape[:-1] + (3, 3 * phi.shape[-1]))
        var = jnp.einsum("...ij,jk,...ik->...i", B, jnp.asarray(covariance, dtype=float), B)
        return f, jnp.sqrt(var)


def make_load(load: str | AbstractLoad, at=None, direction=None, index: ArrayLike = 0,
              width: float | None = None) -> AbstractLoad:
    """The load strategy of the constructor's keywords: `load` one of "force",
    "wrench", "point" (with `at` an arc length, or a tuple of candidates and their
    `index`), or an `AbstractLoad` itself; with `direction`, that force of known
    direction. Arc lengths are not checked here (the robot checks them)."""
    if isinstance(load, AbstractLoad):
        if at is not None or direction is not None or width is not None:
            raise ValueError("give load_at, load_direction and load_width inside a load object, not beside it")
        return load
    names = ("force", "wrench", "point", "distributed")
    if width is not None and load != "distributed":
        raise ValueError("load_width (m) is given only with load='distributed'")
    if load == "distributed":
        if direction is not None:
            raise ValueError("a load direction applies to a force (load='force' or 'point'), not a distributed load")
        if at is None:
            raise ValueError("load='distributed' needs load_at: the basis' centres (m)")
        return DistributedForce(tuple(np.atleast_1d(np.asarray(at, dtype=float)).tolist()), width)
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
