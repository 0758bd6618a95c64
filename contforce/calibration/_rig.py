"""The rig around the rod as uncertain parameters: the tension lost to friction at
the discs and the direction of gravity."""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import jaxlie
import numpy as np

from ..core import standard_promotion
from ._parameters import AbstractParameter, _positive_sigma


class FrictionLoss(AbstractParameter):
    """The tension a tendon loses to friction at each disc it passes (the robot's
    `disc_friction` μ: e^(−μ) kept per disc; 0.04 ≈ 4 %), for every tendon
    (`tendon=None`, one coordinate) or tendon `tendon` (0-based) alone:
    μ ~ N(`mean`, `sigma`²). For a robot with discs (`discs=`)."""

    sigma: float = eqx.field(static=True)
    mean: float = eqx.field(static=True)
    tendon: int | None = eqx.field(static=True)

    def __init__(self, sigma: float, *, tendon: int | None = None, mean: float = 0.0):
        _positive_sigma("FrictionLoss", sigma)
        if not math.isfinite(mean):
            raise ValueError(f"FrictionLoss: mean must be finite, got {mean!r}")
        self.sigma, self.mean = float(sigma), float(mean)
        self.tendon = None if tendon is None else int(tendon)

    def dim(self, model):
        return 1

    def names(self, model):
        return ("friction_loss",) if self.tendon is None else (f"friction_loss_{self.tendon + 1}",)

    def prior_mean(self, setup):
        return jnp.full(1, self.mean)

    def prior_sigma(self, model):
        return jnp.full(1, self.sigma)

    def check(self, model):
        if not getattr(model, "discs", ()):
            raise ValueError(f"FrictionLoss: the {type(model).__name__} has no discs (give discs=...)")
        if self.tendon is not None and not 0 <= self.tendon < model.num_actuators:
            raise ValueError(f"FrictionLoss: tendon must be in 0..{model.num_actuators - 1}, got {self.tendon}")

    def apply(self, setup, u):
        mu = setup.model.disc_friction
        mu = jnp.full_like(mu, u[0]) if self.tendon is None else mu.at[self.tendon].set(u[0])
        return eqx.tree_at(lambda st: st.model.disc_friction, setup, mu)


class GravityDirection(AbstractParameter):
    r"""The direction of gravity (the robot's `gravity` field, base frame) turned by a
    small rotation: $g = \mathrm{Exp}(\omega)\,g_0$, ω ~ N(0, `sigma`²) per axis (rad).
    Only the two axes across $g_0$ move it; the third (about $g_0$) is left out, so
    the parameter has two coordinates, the rotation about the base's two axes most
    across $g_0$. For a rod whose weight acts on it (`density` > 0)."""

    sigma: float = eqx.field(static=True)

    def __init__(self, sigma: float):
        _positive_sigma("GravityDirection", sigma)
        self.sigma = float(sigma)

    def dim(self, model):
        return 2

    def names(self, model):
        return ("gravity_tilt_1", "gravity_tilt_2")

    def prior_mean(self, setup):
        return jnp.zeros(2)

    def prior_sigma(self, model):
        return jnp.full(2, self.sigma)

    def check(self, model):
        g = getattr(model, "gravity", None)
        if g is None or not np.all(np.isfinite(np.asarray(g))) or np.linalg.norm(np.asarray(g)) == 0:
            raise ValueError(f"GravityDirection: the {type(model).__name__} has no gravity (give gravity=...)")

    def apply(self, setup, u):
        g0 = setup.model.gravity
        axes = _across(g0)
        omega = axes[0] * u[0] + axes[1] * u[1]
        with standard_promotion():
            R = jaxlie.SO3.exp(omega).as_matrix()
        return eqx.tree_at(lambda st: st.model.gravity, setup, R @ g0)


def _across(g):
    """Two unit axes orthogonal to g (and to each other)."""
    g = g / jnp.linalg.norm(g)
    e = jnp.eye(3)[jnp.argmin(jnp.abs(g))]
    a = jnp.cross(g, e)
    a = a / jnp.linalg.norm(a)
    return a, jnp.cross(g, a)


class Precurvature(AbstractParameter):
    r"""The backbone's residual curvature (the robot's `precurvature` $u^*$, body
    frame, 1/m) shifted by δ: $u^* = u^*_0 + \delta$, δ ~ N(0, `sigma`²) on the two
    bending components and, with `twist_sigma`, N(0, `twist_sigma`²) on the twist
    (a third coordinate). For the spatial robot."""

    sigma: float = eqx.field(static=True)
    twist_sigma: float | None = eqx.field(static=True)

    def __init__(self, sigma: float, *, twist_sigma: float | None = None):
        _positive_sigma("Precurvature", sigma)
        if twist_sigma is not None:
            _positive_sigma("Precurvature (twist_sigma)", twist_sigma)
        self.sigma = float(sigma)
        self.twist_sigma = None if twist_sigma is None else float(twist_sigma)

    def dim(self, model):
        return 2 if self.twist_sigma is None else 3

    def names(self, model):
        return ("precurvature_x", "precurvature_y", "precurvature_z")[:self.dim(model)]

    def prior_mean(self, setup):
        return jnp.zeros(self.dim(setup.model))

    def prior_sigma(self, model):
        return jnp.asarray([self.sigma, self.sigma] + ([] if self.twist_sigma is None else [self.twist_sigma]))

    def check(self, model):
        if getattr(model, "precurvature", None) is None:
            raise ValueError(f"Precurvature: the {type(model).__name__} has no precurvature (the spatial robot has)")

    def apply(self, setup, u):
        u_star = setup.model.precurvature
        delta = jnp.concatenate([u, jnp.zeros(u_star.shape[0] - u.shape[0], u.dtype)])
        return eqx.tree_at(lambda st: st.model.precurvature, setup, u_star + delta)
