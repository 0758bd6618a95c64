"""A linear force-sensing model p = p0 ⊕ (Jτ + CF): a reference for the filters."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._model import AbstractForceModel, Linearization, Prediction
from ._results import RESULTS
from ._spaces import SO2, AbstractSpace, Euclidean, ProductSpace


class LinearForceModel(AbstractForceModel):
    r"""$p = p_0 \oplus (J\tau + CF)$ with constant `J` (k, n) and `C` (k, d), on an
    output space (default $\mathbb R^k$, where ⊕ is +).

    It implements the model interface (`cf.AbstractForceModel`), so every filter can
    be checked against the exact Kalman filter, and it is the small-deflection model
    of any robot about an operating point (`LinearForceModel.about(model, tau, F)`,
    which keeps the model's output space). On a manifold output (a rotation, `cf.SO3`)
    its J and C are the exact tangent Jacobians of the retraction, by `jax.jacfwd`.
    """

    p0: Float[Array, " size"]
    J: Float[Array, "k n"]
    C: Float[Array, "k d"]
    space: AbstractSpace = eqx.field(default=None)
    names: tuple[str, ...] | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        space = self.output_space
        if self.J.ndim != 2 or self.C.ndim != 2 or self.J.shape[0] != space.dim or self.C.shape[0] != space.dim:
            raise ValueError(
                f"LinearForceModel: J and C must have {space.dim} rows (the output's tangent dimension), "
                f"got shapes {self.J.shape} and {self.C.shape}")
        if self.p0.shape != (space.size,):
            raise ValueError(f"LinearForceModel: p0 must have shape ({space.size},), got {self.p0.shape}")

    @property
    def num_tendons(self) -> int:
        return self.J.shape[1]

    @property
    def num_actuators(self) -> int:
        return self.J.shape[1]

    @property
    def load_dim(self) -> int:
        return self.C.shape[1]

    @property
    def load_names(self) -> tuple[str, ...]:
        return super().load_names if self.names is None else self.names

    @property
    def output_space(self) -> AbstractSpace:
        return Euclidean(self.J.shape[0]) if self.space is None else self.space

    @classmethod
    def about(cls, model: AbstractForceModel, tau, F) -> LinearForceModel:
        """The first-order model of `model` about `(tau, F)`, on its output space."""
        tau, F = jnp.asarray(tau, dtype=float), jnp.asarray(F, dtype=float)
        lin = model.linearize(tau, F)
        space = model.output_space
        p0 = space.retract(lin.value, -(lin.J @ tau + lin.C @ F))
        return cls(p0, lin.J, lin.C, space, model.load_names)

    def predict(self, tau, F) -> Prediction:
        return Prediction(self.output_space.retract(self.p0, self.J @ tau + self.C @ F), RESULTS.successful)

    def linearize(self, tau, F) -> Linearization:
        if self.space is None or _is_flat(self.space):
            return Linearization(self.predict(tau, F).value, self.J, self.C, RESULTS.successful)
        return super().linearize(tau, F)


def _is_flat(space: AbstractSpace) -> bool:
    """Whether ⊕ is + on `space` (so the tangent Jacobians are J and C themselves)."""
    parts = space.parts if isinstance(space, ProductSpace) else (space,)
    return all(isinstance(p, (Euclidean, SO2)) for p in parts)
