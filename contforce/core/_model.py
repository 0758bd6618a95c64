r"""The model interface: what every layer above a robot model (filters, bounds,
sensor studies, propagation, the Monte Carlo, sweeps, `estimate`, figures) uses.

A force-sensing model maps the actuation $\tau$ (n actuators) and the load $F$ (d
components) to an output $p = g(\tau, F)$ in its `output_space` (for the planar
robot the tip pose $[x, y, \theta]$ on $\mathbb R^2 \times SO(2)$). A measurement is
the output and the actuation, each with noise in its tangent space:

$$z = [\,g(\tau, F) \oplus v_p;\ \tau + v_\tau\,],\qquad v \sim N(0, Q),$$

so it lives in `measurement_space` = output space × $\mathbb R^n$, with tangent
dimension `output_space.dim + n` (the size of Q). J = ∂p/∂τ and C = ∂p/∂F are in
the output's tangent space, and the measurement Jacobian on $x = [\tau, F]$ is
$H = \begin{bmatrix} J & C \\ I & 0 \end{bmatrix}$.

A model implements `num_actuators`, `load_dim`, `output_space`, `predict` and
(optionally, for speed) `linearize`; the rest is built here from them. Both
never raise inside jit or vmap: a failed solve reports its `result` (a
`cf.RESULTS`), the values are then not valid.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._results import RESULTS
from ._spaces import AbstractSpace, Euclidean, ProductSpace


class Prediction(eqx.Module):
    """The model's output `value` at one (τ, F) (stored coordinates of its output
    space) and the `result` of the solve behind it."""

    value: Float[Array, " size"]
    result: RESULTS

    @property
    def ok(self):
        """Whether the solve succeeded (a boolean array)."""
        return self.result == RESULTS.successful


class Linearization(eqx.Module):
    """The output `value`, J = ∂p/∂τ (dim, n) and C = ∂p/∂F (dim, d) in the output's
    tangent space, and the `result` of the solve behind them."""

    value: Float[Array, " size"]
    J: Float[Array, "dim n"]
    C: Float[Array, "dim d"]
    result: RESULTS

    @property
    def ok(self):
        """Whether the solve succeeded (a boolean array)."""
        return self.result == RESULTS.successful


class AbstractForceModel(eqx.Module):
    """A force-sensing model (see the module docstring). Subclasses implement
    `num_actuators`, `load_dim`, `output_space` and `predict`; `linearize` defaults
    to `jax.jacfwd` of `predict` in the output's tangent space."""

    @property
    @abc.abstractmethod
    def num_actuators(self) -> int:
        """n, the length of the actuation vector τ."""

    @property
    @abc.abstractmethod
    def load_dim(self) -> int:
        """d, the length of the load vector F that the filters estimate."""

    @property
    @abc.abstractmethod
    def output_space(self) -> AbstractSpace:
        """Where the output p = g(τ, F) lives."""

    @abc.abstractmethod
    def predict(self, actuation: Float[Array, " n"], load: Float[Array, " d"]) -> Prediction:
        """The output at (τ, F), never raising."""

    @property
    def load_names(self) -> tuple[str, ...]:
        """Labels of the load's components (SI units)."""
        return tuple(f"F{i + 1}" for i in range(self.load_dim))

    @property
    def actuator_names(self) -> tuple[str, ...]:
        """Labels of the actuators (SI units)."""
        return tuple(f"tau{i + 1}" for i in range(self.num_actuators))

    def linearize(self, actuation: Float[Array, " n"], load: Float[Array, " d"]) -> Linearization:
        """The output and its tangent-space Jacobians at (τ, F), never raising. The
        default differentiates `predict` by `jax.jacfwd`:
        J = ∂(g(τ + δτ, F) ⊖ g(τ, F))/∂δτ at 0, and likewise C."""
        space = self.output_space
        pred = self.predict(actuation, load)

        def tangent(t, f):
            return space.residual(self.predict(t, f).value, pred.value)

        J, C = jax.jacfwd(tangent, argnums=(0, 1))(actuation, load)
        return Linearization(pred.value, J, C, pred.result)

    # Built from the above: the measurement z = [p ⊕ v_p; τ + v_τ].

    @property
    def measurement_space(self) -> ProductSpace:
        """Where a measurement lives: the output space, then the actuators."""
        return ProductSpace(self.output_space, Euclidean(self.actuator_names))

    def measurement(self, output: Float[Array, " size"], actuation: Float[Array, " n"]) -> Float[Array, " m"]:
        """The noise-free measurement of an output and an actuation."""
        return jnp.concatenate([output, actuation])

    def split_measurement(self, z: Float[Array, " m"]) -> tuple[Float[Array, " size"], Float[Array, " n"]]:
        """A measurement's output part and its actuator part."""
        k = self.output_space.size
        return z[:k], z[k:]

    def measurement_jacobian(self, J: Float[Array, "dim n"], C: Float[Array, "dim d"]) -> Float[Array, "mt k"]:
        """$H = \\begin{bmatrix} J & C \\\\ I & 0 \\end{bmatrix}$: the measurement's tangent
        Jacobian with respect to $x = [\\tau, F]$."""
        n, d = self.num_actuators, self.load_dim
        return jnp.block([[J, C], [jnp.eye(n, dtype=J.dtype), jnp.zeros((n, d), dtype=J.dtype)]])

    def residual(self, z: Float[Array, " m"], h: Float[Array, " m"]) -> Float[Array, " mt"]:
        """$z \\ominus h$ in the measurement's tangent space (what Q⁻¹ weighs)."""
        return self.measurement_space.residual(z, h)

    def actuator_block(self, Q: Float[Array, "mt mt"]) -> Float[Array, "n n"]:
        """The actuators' block of a measurement covariance."""
        k = self.output_space.dim
        return Q[k:, k:]


def check_model(model, where: str = "model") -> None:
    """Raise a TypeError naming `where` if `model` does not implement the interface."""
    if not isinstance(model, AbstractForceModel):
        raise TypeError(f"{where} must be a contforce model (a cf.AbstractForceModel), got {type(model).__name__}")
