"""The planar tendon-driven continuum robot of Rucker & Webster (2011), section II."""

from __future__ import annotations

import math
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..core import SO2, AbstractForceModel, Euclidean, Linearization, Prediction, ProductSpace, concrete
from ..numerics import Stability
from ._solve import RodSolution, jacobians, solve_rod, stability, tip_pose, tip_pose_and_jacobians
from ._solver import ShootingSolver


PAPER_LENGTH = 0.242  # m
PAPER_DIAMETER = 0.8e-3  # m, spring steel ASTM A228
PAPER_YOUNGS_MODULUS = 210e9  # Pa


def _check_positive(name: str, value, unit: str) -> None:
    arr = concrete(value)
    if arr is None:
        return
    if arr.shape != ():
        raise ValueError(f"PlanarTendonRobot: {name} must be a scalar ({unit}), got shape {arr.shape}")
    if not np.isfinite(arr) or arr <= 0:
        raise ValueError(
            f"PlanarTendonRobot: {name} must be a positive finite number ({unit}), got {float(arr)!r}"
        )


def _check_terminations(terms: np.ndarray, length: float) -> None:
    if not np.all(np.isfinite(terms)):
        raise ValueError(
            f"PlanarTendonRobot: tendon_terminations must be finite, got {terms.tolist()}"
        )
    if np.any(terms <= 0) or np.any(terms > length * (1 + 1e-12)):
        raise ValueError(
            "PlanarTendonRobot: tendon_terminations must lie in (0, length] = "
            f"(0, {length}] m, got {terms.tolist()}"
        )
    if np.any(np.diff(terms) <= 0):
        raise ValueError(
            "PlanarTendonRobot: tendon_terminations must be strictly increasing, got "
            f"{terms.tolist()}"
        )


class PlanarTendonRobot(AbstractForceModel):
    r"""A planar, tendon-driven continuum robot: an inextensible, unshearable elastic
    rod (a planar elastica) of length $L$ and bending stiffness $EI$, clamped at its
    base, bent by tendons that terminate at arc lengths $s_1 < \dots < s_n \le L$,
    and loaded by a force $F = [F_x, F_y]$ (and optionally a moment $M$) at its tip.

    With state $[x, y, \theta, u]$ along the arc length $s$ (paper eq. 7),

    $$x' = \cos\theta,\quad y' = \sin\theta,\quad \theta' = u,\quad
      u' = (F_x \sin\theta - F_y \cos\theta)/EI,$$

    base conditions $x(0) = y(0) = \theta(0) = 0$, a curvature jump
    $u(s_k^+) = u(s_k^-) - \tau_k/EI$ where tendon $k$ terminates, and a free tip
    $u(L^+) = M/EI$ (the paper's $u(L) = \tau_2/EI$ when the last tendon ends at the
    tip and $M = 0$; paper eq. 8). The tip pose is $p = g(\tau, F) = [x, y, \theta](L)$.

    The paper's robot is the default: $L = 242$ mm, a 0.8 mm spring-steel backbone with
    $E = 210$ GPa ($EI \approx 4.222\times10^{-3}$ N m²), tendons ending at $L/2$ and $L$.
    Every field may be a traced JAX value (for gradients with respect to the robot's
    parameters); concrete values are validated at construction.

    **Arguments:**

    - `length`: backbone length $L$ (m).
    - `diameter`: backbone diameter $d$ (m); with `youngs_modulus` gives $EI = E\pi d^4/64$.
    - `youngs_modulus`: Young's modulus $E$ (Pa).
    - `EI`: bending stiffness (N m²). If given, it is used directly and `diameter` and
        `youngs_modulus` are not used (they are stored as None).
    - `tendon_terminations`: arc lengths (m) where the tendons terminate, strictly
        increasing in $(0, L]$; default $(L/2, L)$. The number of entries is the number
        of actuators, so `tau` has that length.
    - `solver`: the `ShootingSolver` every solve of this robot uses (a strategy, as in
        diffrax); default `ShootingSolver()`.

    As a force-sensing model (`cf.AbstractForceModel`) its actuation is τ (n), its
    load the tip force F (2), its output the tip pose on $\mathbb R^2 \times SO(2)$
    (angle residuals wrapped), and `linearize` gives $p$, J and C from one
    forward-mode pass.

    SI units throughout: m, rad, N, N m.
    """

    length: Float[Array, ""]
    diameter: Float[Array, ""] | None
    youngs_modulus: Float[Array, ""] | None
    bending_stiffness: Float[Array, ""]
    tendon_terminations: Float[Array, " n"]
    has_free_tip_segment: bool = eqx.field(static=True)
    solver: ShootingSolver

    def __init__(
        self,
        length: ArrayLike = PAPER_LENGTH,
        diameter: ArrayLike | None = PAPER_DIAMETER,
        youngs_modulus: ArrayLike | None = PAPER_YOUNGS_MODULUS,
        *,
        EI: ArrayLike | None = None,
        tendon_terminations: ArrayLike | None = None,
        solver: ShootingSolver | None = None,
    ):
        if solver is not None and not isinstance(solver, ShootingSolver):
            raise TypeError(f"PlanarTendonRobot: solver must be a ShootingSolver, got {type(solver).__name__}")
        self.solver = ShootingSolver() if solver is None else solver
        _check_positive("length", length, "m")
        self.length = jnp.asarray(length, dtype=float)
        if EI is None:
            if diameter is None or youngs_modulus is None:
                raise ValueError(
                    "PlanarTendonRobot: give either EI, or both diameter and youngs_modulus"
                )
            _check_positive("diameter", diameter, "m")
            _check_positive("youngs_modulus", youngs_modulus, "Pa")
            self.diameter = jnp.asarray(diameter, dtype=float)
            self.youngs_modulus = jnp.asarray(youngs_modulus, dtype=float)
            self.bending_stiffness = self.youngs_modulus * math.pi * self.diameter**4 / 64
        else:
            _check_positive("EI", EI, "N m^2")
            self.diameter = None
            self.youngs_modulus = None
            self.bending_stiffness = jnp.asarray(EI, dtype=float)
        if tendon_terminations is None:
            # The paper's robot: tendon 1 ends at L/2, tendon 2 at the tip.
            self.tendon_terminations = jnp.stack([self.length / 2, self.length])
            last_at_tip = True
        else:
            terms = jnp.asarray(tendon_terminations, dtype=float)
            if terms.ndim != 1 or terms.shape[0] == 0:
                raise ValueError(
                    "PlanarTendonRobot: tendon_terminations must be a non-empty 1-D sequence "
                    f"of arc lengths (m), got shape {terms.shape}"
                )
            self.tendon_terminations = terms
            concrete_terms = concrete(tendon_terminations)
            concrete_length = concrete(length)
            if concrete_terms is not None and concrete_length is not None:
                _check_terminations(concrete_terms, float(concrete_length))
                last_at_tip = bool(
                    np.isclose(concrete_terms[-1], concrete_length, rtol=1e-12, atol=0.0)
                )
            else:
                # Traced terminations: integrate a (possibly empty) free tip segment.
                last_at_tip = False
        self.has_free_tip_segment = not last_at_tip

    def __repr__(self) -> str:
        """The robot with its parameters' values (SI), not only their shapes."""
        return eqx.tree_pformat(self, short_arrays=False)

    @property
    def num_tendons(self) -> int:
        """The number of tendons (actuators), i.e. the length of `tau`."""
        return self.tendon_terminations.shape[0]

    @property
    def EI(self) -> Float[Array, ""]:
        """Bending stiffness $EI$ (N m²)."""
        return self.bending_stiffness

    def segments(self) -> list[tuple[Array, Array, int | None]]:
        """The integration segments `(start, end, tendon)`: the backbone between
        consecutive tendon terminations, and `tendon` the index of the tendon that
        terminates at `end` (None for a free tip segment past the last termination).
        When the last tendon ends at the tip its segment ends exactly at `length`."""
        out = []
        start = jnp.zeros((), dtype=self.length.dtype)
        n = self.num_tendons
        for k in range(n):
            if k == n - 1 and not self.has_free_tip_segment:
                end = self.length
            else:
                end = self.tendon_terminations[k]
            out.append((start, end, k))
            start = end
        if self.has_free_tip_segment:
            out.append((start, self.length, None))
        return out

    # The model interface (`cf.AbstractForceModel`).

    @property
    def num_actuators(self) -> int:
        return self.num_tendons

    @property
    def load_dim(self) -> int:
        return 2

    @property
    def load_names(self) -> tuple[str, ...]:
        return ("Fx", "Fy")

    @property
    def output_space(self) -> ProductSpace:
        return ProductSpace(Euclidean(("x", "y")), SO2("theta"))

    def predict(self, tau, F) -> Prediction:
        """The tip pose at `(tau, F)` and the solve's result, never raising."""
        sol = solve_rod(self, tau, F)
        return Prediction(sol.tip_pose, sol.result)

    def linearize(self, tau, F) -> Linearization:
        """The tip pose, J and C at `(tau, F)` from one forward-mode pass, never raising
        (NaNs and the failure's `result` on a failed solve)."""
        p, J, C, sol = tip_pose_and_jacobians(self, tau, F)
        return Linearization(p, J, C, sol.result)

    # The robot's own API (see `contforce.solve_rod` and friends).

    def solve(self, tau, F, **kwargs) -> RodSolution:
        """Solve the boundary-value problem; see `contforce.solve_rod`."""
        return solve_rod(self, tau, F, **kwargs)

    def tip_pose(self, tau, F, **kwargs) -> Float[Array, "3"]:
        """The tip pose $p = g(\\tau, F) = [x, y, \\theta]$ (m, m, rad); see
        `contforce.tip_pose`."""
        return tip_pose(self, tau, F, **kwargs)

    def jacobians(self, tau, F, **kwargs) -> tuple[Float[Array, "3 n"], Float[Array, "3 2"]]:
        """$J = \\partial p/\\partial\\tau$ (3×n) and $C = \\partial p/\\partial F$ (3×2) by
        `jax.jacfwd`; see `contforce.jacobians`."""
        return jacobians(self, tau, F, **kwargs)

    def tip_pose_and_jacobians(self, tau, F, **kwargs):
        """`(p, J, C, solution)` in one forward-mode pass; see
        `contforce.tip_pose_and_jacobians`."""
        return tip_pose_and_jacobians(self, tau, F, **kwargs)

    def stability(self, tau, F, **kwargs) -> Stability:
        """The elastic stability of the equilibrium at `(tau, F)` (a `cf.Stability`);
        see `contforce.planar.stability`."""
        return stability(self, tau, F, **kwargs)
