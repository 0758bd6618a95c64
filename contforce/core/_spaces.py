r"""Measurement spaces: where a model's output and a measurement live.

A space has `size` ambient coordinates (how a value is stored in a flat array) and
a tangent space of dimension `dim` (where noise, covariances, residuals and the
Jacobians J and C live). Two operations connect them, as on any manifold:

- `retract(h, v)` = $h \oplus v$: the value reached from `h` by the tangent step
  `v` (noise is drawn as $z = h \oplus v$, $v \sim N(0, Q)$);
- `residual(z, h)` = $z \ominus h$: the tangent step from `h` to `z` (what a filter
  weighs by $Q^{-1}$; never `z - h` on a rotation).

`Euclidean` is a vector space (⊕ is +), `SO2` an angle (residuals wrapped to
(−π, π]), `SO3` a rotation stored as a unit quaternion (w, x, y, z) with world-frame
tangent, $R \oplus \delta\phi = \mathrm{Exp}(\delta\phi) R$ and
$z \ominus h = \mathrm{Log}(R_z R_h^\top)$ (by `jaxlie`), and `ProductSpace` the
concatenation of several. A model declares its output space; filters, bounds and
the Monte Carlo use only these operations and sizes.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import jaxlie
from jaxtyping import Array, Float

from ._precision import standard_promotion


class AbstractSpace(eqx.Module):
    """A measurement space: `size` stored coordinates, a `dim`-dimensional tangent."""

    @property
    @abc.abstractmethod
    def size(self) -> int:
        """The number of stored (ambient) coordinates of a value."""

    @property
    @abc.abstractmethod
    def dim(self) -> int:
        """The tangent dimension: the size of a residual, a noise sample, a row block of J."""

    @property
    @abc.abstractmethod
    def names(self) -> tuple[str, ...]:
        """One label for each tangent component (for tables, plots and configs)."""

    @abc.abstractmethod
    def residual(self, z: Float[Array, " size"], h: Float[Array, " size"]) -> Float[Array, " dim"]:
        """$z \\ominus h$: the tangent step from `h` to `z`."""

    @abc.abstractmethod
    def retract(self, h: Float[Array, " size"], v: Float[Array, " dim"]) -> Float[Array, " size"]:
        """$h \\oplus v$: the value reached from `h` by the tangent step `v`."""

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """One label for each stored coordinate (a log's columns); by default the
        tangent's `names`, for a space stored in as many coordinates as its dimension."""
        if self.size != self.dim:
            raise NotImplementedError(f"{type(self).__name__} must name its {self.size} stored coordinates")
        return self.names

    def coordinate_errors(self, values) -> list[tuple[int, str]]:
        """Rows of `values` ((T, size), NumPy) that are not points of the space, as
        `(row, what is wrong)`; none by default (every vector is a point)."""
        return []

    def mean(self, points: Float[Array, "K size"], weights: Float[Array, " K"]) -> Float[Array, " size"]:
        """The weighted mean of `points` (weights summing to one): on a manifold, the
        fixed point of $\\bar h \\leftarrow \\bar h \\oplus \\sum_j w_j (h_j \\ominus \\bar h)$
        from the first point (three iterations: exact for a vector space and to second
        order in the spread for a rotation, which is what an unscented transform needs)."""
        m = points[0]
        for _ in range(3):
            m = self.retract(m, weights @ jax.vmap(lambda p: self.residual(p, m))(points))
        return m


class Euclidean(AbstractSpace):
    """A vector space $\\mathbb R^n$ (positions, actuator values, forces): ⊕ is +."""

    components: tuple[str, ...] = eqx.field(static=True)

    def __init__(self, components: int | tuple[str, ...] | list[str]):
        if isinstance(components, int):
            if components < 0:
                raise ValueError(f"Euclidean: the dimension must be >= 0, got {components}")
            components = tuple(f"e{i + 1}" for i in range(components))
        self.components = tuple(str(c) for c in components)

    @property
    def size(self) -> int:
        return len(self.components)

    @property
    def dim(self) -> int:
        return len(self.components)

    @property
    def names(self) -> tuple[str, ...]:
        return self.components

    def residual(self, z, h):
        return z - h

    def retract(self, h, v):
        return h + v

    def mean(self, points, weights):
        return weights @ points


class SO2(AbstractSpace):
    """An angle (rad), stored as itself: ⊕ is +, and a residual is wrapped to
    (−π, π] (left untouched, bit for bit, when it already lies there)."""

    name: str = eqx.field(static=True, default="theta")

    @property
    def size(self) -> int:
        return 1

    @property
    def dim(self) -> int:
        return 1

    @property
    def names(self) -> tuple[str, ...]:
        return (self.name,)

    def residual(self, z, h):
        d = z - h
        wrapped = d - 2 * jnp.pi * jnp.round(d / (2 * jnp.pi))
        return jnp.where(jnp.abs(d) <= jnp.pi, d, wrapped)

    def retract(self, h, v):
        return h + v

    def mean(self, points, weights):
        # The plain weighted mean where the points lie within π of each other (the
        # same numbers as a vector space's), else the mean of the unwrapped angles.
        spread = jnp.max(jnp.abs(points - points[0][None]))
        unwrapped = points[0] + weights @ jax.vmap(lambda p: self.residual(p, points[0]))(points)
        return jnp.where(spread <= jnp.pi, weights @ points, unwrapped)


class SO3(AbstractSpace):
    """A rotation, stored as a unit quaternion (w, x, y, z) (4 coordinates) with a
    3-dimensional world-frame tangent: $R \\oplus \\delta\\phi = \\mathrm{Exp}(\\delta\\phi)R$,
    $z \\ominus h = \\mathrm{Log}(R_z R_h^\\top)$ (the spatial robot's convention). The maths is `jaxlie.SO3`'s; a quaternion and its negative are the same
    rotation."""

    prefix: str = eqx.field(static=True, default="phi")

    @property
    def size(self) -> int:
        return 4

    @property
    def dim(self) -> int:
        return 3

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"{self.prefix}_{a}" for a in "xyz")

    #: How far from 1 a stored quaternion's norm may be (a logged quaternion's rounding).
    norm_tolerance: float = eqx.field(static=True, default=1e-6)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return ("qw", "qx", "qy", "qz") if self.prefix == "phi" else tuple(f"{self.prefix}_q{a}" for a in "wxyz")

    def coordinate_errors(self, values):
        import numpy as np

        norms = np.linalg.norm(np.asarray(values, dtype=float), axis=1)
        what = f"({', '.join(self.coordinate_names)}) is not a unit quaternion: its norm is"
        return [(int(i), f"{what} {norms[i]:.9g} (within {self.norm_tolerance:g} of 1 is accepted)")
                for i in np.nonzero(np.abs(norms - 1) > self.norm_tolerance)[0]]

    def residual(self, z, h):
        with standard_promotion():
            return (jaxlie.SO3(z) @ jaxlie.SO3(h).inverse()).log()

    def retract(self, h, v):
        with standard_promotion():
            return (jaxlie.SO3.exp(v) @ jaxlie.SO3(h)).wxyz


class ProductSpace(AbstractSpace):
    """The concatenation of several spaces: a value is their stored coordinates one
    after the other, a tangent vector their tangent vectors."""

    parts: tuple[AbstractSpace, ...]

    def __init__(self, *parts: AbstractSpace):
        flat = []
        for part in parts:
            if not isinstance(part, AbstractSpace):
                raise TypeError(f"ProductSpace: every part must be a space, got {part!r}")
            flat.extend(part.parts if isinstance(part, ProductSpace) else [part])
        self.parts = tuple(flat)

    @property
    def size(self) -> int:
        return sum(p.size for p in self.parts)

    @property
    def dim(self) -> int:
        return sum(p.dim for p in self.parts)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for p in self.parts for n in p.names)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(n for p in self.parts for n in p.coordinate_names)

    def coordinate_errors(self, values):
        out, start = [], 0
        for p in self.parts:
            out.extend(p.coordinate_errors(values[:, start:start + p.size]))
            start += p.size
        return sorted(out)

    def _split(self, x, sizes):
        out, start = [], 0
        for s in sizes:
            out.append(x[start:start + s])
            start += s
        return out

    def residual(self, z, h):
        sizes = [p.size for p in self.parts]
        pieces = [p.residual(a, b) for p, a, b in zip(self.parts, self._split(z, sizes), self._split(h, sizes))]
        return jnp.concatenate(pieces)

    def retract(self, h, v):
        pieces = [p.retract(a, b) for p, a, b in zip(self.parts, self._split(h, [p.size for p in self.parts]),
                                                     self._split(v, [p.dim for p in self.parts]))]
        return jnp.concatenate(pieces)

    def mean(self, points, weights):
        sizes = [p.size for p in self.parts]
        starts = [sum(sizes[:i]) for i in range(len(sizes))]
        return jnp.concatenate([p.mean(points[:, a:a + s], weights) for p, a, s in zip(self.parts, starts, sizes)])

    def tangent_slices(self) -> tuple[slice, ...]:
        """Where each part's components lie in a tangent vector."""
        out, start = [], 0
        for p in self.parts:
            out.append(slice(start, start + p.dim))
            start += p.dim
        return tuple(out)

