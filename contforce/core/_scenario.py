"""The scenario type: the true actuation and load over T steps."""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Array, Float


class Scenario(eqx.Module):
    """True actuation `tau` (T, n) and load `F` (T, d), SI (for the planar robot N m
    and the tip force in N), one row per step t = 0…T−1."""

    tau: Float[Array, "T n"]
    F: Float[Array, "T d"]
    name: str = eqx.field(static=True, default="scenario")

    def __check_init__(self):
        if self.tau.ndim != 2 or self.F.ndim != 2:
            raise ValueError(
                f"Scenario {self.name!r}: tau must be (T, n) and F (T, d), got {self.tau.shape} and {self.F.shape}"
            )
        if self.tau.shape[0] != self.F.shape[0]:
            raise ValueError(f"Scenario {self.name!r}: tau and F must have the same number of steps")
        if not (np.all(np.isfinite(np.asarray(self.tau))) and np.all(np.isfinite(np.asarray(self.F)))):
            raise ValueError(f"Scenario {self.name!r}: tau and F must be finite")

    @property
    def num_steps(self) -> int:
        return self.tau.shape[0]
