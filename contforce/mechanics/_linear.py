"""A linear force-sensing model p = p0 + Jτ + CF: a reference for the filters."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


class LinearForceModel(eqx.Module):
    """`p = p0 + J τ + C F` with constant `J` (3, n) and `C` (3, 2).

    It implements the model interface the filters use (`num_tendons`, `linearize`,
    `predict`), so every filter can be checked against the exact Kalman filter, and
    it is the small-deflection model of any robot about an operating point
    (`LinearForceModel.about(robot, tau, F)`)."""

    p0: Float[Array, "3"]
    J: Float[Array, "3 n"]
    C: Float[Array, "3 2"]

    @property
    def num_tendons(self) -> int:
        return self.J.shape[1]

    @classmethod
    def about(cls, robot, tau, F):
        """The first-order model of `robot` about `(tau, F)`."""
        p, J, C, _ = robot.linearize(jnp.asarray(tau, dtype=float), jnp.asarray(F, dtype=float))
        return cls(p - J @ jnp.asarray(tau) - C @ jnp.asarray(F), J, C)

    def predict(self, tau, F, *, solver=None):
        del solver
        return self.p0 + self.J @ tau + self.C @ F, jnp.array(True)

    def linearize(self, tau, F, *, solver=None):
        p, ok = self.predict(tau, F)
        return p, self.J, self.C, ok
