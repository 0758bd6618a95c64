r"""What a calibration may change: the uncertain parameters, each with its Gaussian
prior, as small strategy modules acting on a `Setup`.

A `Setup` is everything between a robot's true state and the numbers a rig logs:
the force-sensing model (its stiffness, tendon routing, weight, …), the scale between
a measured tension and the tension along the tendon, and the sensor's frame. Each
parameter owns a few unconstrained coordinates $u$ with the prior
$u \sim N(u_0, \mathrm{diag}(\sigma^2))$ and says how they change the setup
(`apply`). Positive quantities (stiffness, tension and offset scales) live on a log
scale: $u = \log s$, so $\sigma$ is a relative σ (0.2 ≈ ±20 %) and the value can
never turn negative.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Sequence

import equinox as eqx
import jax.numpy as jnp
import jaxlie
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..core import SO2, SO3, AbstractForceModel, standard_promotion


def frame_dim(model: AbstractForceModel) -> int:
    """The dimension of the space the model's output lives in: 2 for a planar model
    (its output holds an SO(2) angle), else 3."""
    parts = getattr(model.output_space, "parts", (model.output_space,))
    return 2 if any(isinstance(p, SO2) for p in parts) else 3


class Setup(eqx.Module):
    r"""A model as a rig sees it.

    **Fields:**

    - `model`: the force-sensing model (`cf.AbstractForceModel`), in the robot's base
        frame.
    - `tension_scale` (n,): actuation along the tendon = `tension_scale` × measured.
    - `frame_rotation` (D, D) and `frame_translation` (D,): the sensor frame, the
        rigid transform from the sensor's coordinates to the base's,
        $p_\text{base} = R\,p_\text{sensor} + t$ (D = 3, or 2 for a planar model).
    - `load_transmission`: the share of a logged known load that reaches the robot
        (a weight hung over a pulley: the log gives m g along the measured direction,
        the pulley's friction keeps part of it); default 1. Only calibration data's
        known loads are scaled by it.
    """

    model: AbstractForceModel
    tension_scale: Float[Array, " n"]
    frame_rotation: Float[Array, "D D"]
    frame_translation: Float[Array, " D"]
    load_transmission: Float[Array, ""]

    def __init__(self, model, tension_scale=None, frame_rotation=None, frame_translation=None,
                 load_transmission=1.0):
        D = frame_dim(model)
        self.model = model
        n = model.num_actuators
        self.tension_scale = jnp.ones(n) if tension_scale is None else jnp.asarray(tension_scale, dtype=float)
        self.frame_rotation = jnp.eye(D) if frame_rotation is None else jnp.asarray(frame_rotation, dtype=float)
        self.frame_translation = (jnp.zeros(D) if frame_translation is None
                                  else jnp.asarray(frame_translation, dtype=float))
        self.load_transmission = jnp.asarray(load_transmission, dtype=float)

    def to_sensor(self, value: Float[Array, " size"]) -> Float[Array, " size"]:
        """A model output (base frame) in the sensor's coordinates: every Euclidean
        part as D-vectors, $p_s = R^\\top(p_b - t)$; an SO(3) part
        $R_s = R^\\top R_b$; an SO(2) angle $\\theta_s = \\theta_b - \\phi$."""
        R, t = self.frame_rotation, self.frame_translation
        D = t.shape[0]
        space = self.model.output_space
        parts = getattr(space, "parts", (space,))
        pieces, start = [], 0
        for part in parts:
            piece = value[start:start + part.size]
            start += part.size
            if isinstance(part, SO3):
                with standard_promotion():
                    q = jaxlie.SO3.from_matrix(R.T) @ jaxlie.SO3(piece)
                piece = q.wxyz
            elif isinstance(part, SO2):
                piece = piece - jnp.arctan2(R[1, 0], R[0, 0])
            else:
                points = piece.reshape(-1, D)
                piece = ((points - t[None, :]) @ R).reshape(-1)
            pieces.append(piece)
        return jnp.concatenate(pieces)

    def to_base(self, vector: Float[Array, " D"]) -> Float[Array, " D"]:
        """A direction given in the sensor's coordinates, in the base's ($R v$)."""
        return self.frame_rotation @ vector


class AbstractParameter(eqx.Module):
    """An uncertain parameter: `dim(model)` unconstrained coordinates with the prior
    N(`prior_mean(setup)`, diag(`prior_sigma`²)), their `names`, and `apply(setup,
    u)`, the setup with them set. `value(u)` is the quantity the coordinates stand
    for (the scale itself for a log-scale parameter)."""

    @abc.abstractmethod
    def dim(self, model: AbstractForceModel) -> int:
        """How many coordinates this parameter has on `model`."""

    @abc.abstractmethod
    def names(self, model: AbstractForceModel) -> tuple[str, ...]:
        """The coordinates' names."""

    @abc.abstractmethod
    def prior_mean(self, setup: Setup) -> Float[Array, " p"]:
        """u₀, the prior mean of the coordinates on the nominal setup."""

    @abc.abstractmethod
    def prior_sigma(self, model: AbstractForceModel) -> Float[Array, " p"]:
        """σ of the coordinates' prior."""

    @abc.abstractmethod
    def apply(self, setup: Setup, u: Float[Array, " p"]) -> Setup:
        """The nominal `setup` with the coordinates set to `u` (traceable)."""

    def value(self, u: Float[Array, " p"]) -> Float[Array, " p"]:
        """What the coordinates stand for (default: themselves)."""
        return u

    def check(self, model: AbstractForceModel) -> None:
        """Raise a ValueError naming what is wrong if this parameter cannot act on
        `model`."""


def _positive_sigma(name, sigma, shape=()):
    arr = np.asarray(sigma, dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name}: sigma must be positive and finite with shape {shape}, got {sigma!r}")
    return arr


class _LogScale(AbstractParameter):
    """A positive scale s = exp(u), prior log s ~ N(log `mean`, `sigma`²)."""

    sigma: float = eqx.field(static=True)
    mean: float = eqx.field(static=True)

    def dim(self, model):
        return 1

    def prior_mean(self, setup):
        return jnp.full(1, math.log(self.mean))

    def prior_sigma(self, model):
        return jnp.full(1, self.sigma)

    def value(self, u):
        return jnp.exp(u)


def _check_scale(name, sigma, mean):
    _positive_sigma(name, sigma)
    if not (math.isfinite(mean) and mean > 0):
        raise ValueError(f"{name}: mean must be a positive scale, got {mean!r}")


class Scale(_LogScale):
    """Any positive array field of the model, scaled: field = nominal × s, with
    log s ~ N(log `mean`, `sigma`²). `where` selects the field the equinox way
    (`lambda robot: robot.density`); `name` labels it."""

    where: Callable = eqx.field(static=True)
    label: str = eqx.field(static=True)

    def __init__(self, where: Callable, sigma: float, *, mean: float = 1.0, name: str = "scale"):
        _check_scale(f"Scale({name!r})", sigma, mean)
        self.where, self.sigma, self.mean, self.label = where, float(sigma), float(mean), str(name)

    def names(self, model):
        return (self.label,)

    def apply(self, setup, u):
        s = jnp.exp(u[0])
        return eqx.tree_at(lambda st: self.where(st.model), setup, replace_fn=lambda x: x * s)


class Offset(AbstractParameter):
    """Any array field of the model, shifted: field = nominal + u, u ~ N(`mean`,
    `sigma`²) per component (`where` as for `Scale`; `shape` the field's shape)."""

    where: Callable = eqx.field(static=True)
    sigma: tuple[float, ...] = eqx.field(static=True)
    mean: tuple[float, ...] = eqx.field(static=True)
    label: str = eqx.field(static=True)

    def __init__(self, where: Callable, sigma: ArrayLike, *, mean: ArrayLike | None = None, name: str = "offset"):
        sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
        _positive_sigma(f"Offset({name!r})", sigma, sigma.shape)
        mean = np.zeros_like(sigma) if mean is None else np.broadcast_to(np.asarray(mean, dtype=float), sigma.shape)
        self.where, self.label = where, str(name)
        self.sigma, self.mean = tuple(map(float, sigma)), tuple(map(float, mean))

    def dim(self, model):
        return len(self.sigma)

    def names(self, model):
        return (self.label,) if len(self.sigma) == 1 else tuple(f"{self.label}{i + 1}" for i in range(len(self.sigma)))

    def prior_mean(self, setup):
        return jnp.asarray(self.mean)

    def prior_sigma(self, model):
        return jnp.asarray(self.sigma)

    def check(self, model):
        shape = jnp.shape(self.where(model))
        if int(np.prod(shape)) != len(self.sigma):
            raise ValueError(f"Offset({self.label!r}): the field has shape {shape}, sigma has {len(self.sigma)} entries")

    def apply(self, setup, u):
        return eqx.tree_at(lambda st: self.where(st.model), setup, replace_fn=lambda x: x + u.reshape(jnp.shape(x)))


_STIFFNESS_PARTS = {  # the spatial robot's (field, diagonal mask)
    "bending": ("K_bt", (1.0, 1.0, 0.0)),
    "torsion": ("K_bt", (0.0, 0.0, 1.0)),
    "shear": ("K_se", (1.0, 1.0, 0.0)),
    "extension": ("K_se", (0.0, 0.0, 1.0)),
}


class StiffnessScale(_LogScale):
    """A scale on the rod's stiffness, `part` = "bending" (EI: the planar robot's
    `bending_stiffness`, the spatial robot's bending rows of `K_bt`; the effect of
    Young's modulus on bending), "torsion" (GJ), "shear" (GA) or "extension" (EA):
    log s ~ N(log `mean`, `sigma`²)."""

    part: str = eqx.field(static=True)

    def __init__(self, sigma: float, *, part: str = "bending", mean: float = 1.0):
        if part not in _STIFFNESS_PARTS:
            raise ValueError(f"StiffnessScale: part must be one of {', '.join(_STIFFNESS_PARTS)}, got {part!r}")
        _check_scale("StiffnessScale", sigma, mean)
        self.part, self.sigma, self.mean = part, float(sigma), float(mean)

    def names(self, model):
        return (f"{self.part}_stiffness_scale",)

    def check(self, model):
        if hasattr(model, "K_bt"):
            return
        if not hasattr(model, "bending_stiffness") or self.part != "bending":
            raise ValueError(f"StiffnessScale(part={self.part!r}) cannot act on a {type(model).__name__}")

    def apply(self, setup, u):
        s = jnp.exp(u[0])
        if not hasattr(setup.model, "K_bt"):
            return eqx.tree_at(lambda st: st.model.bending_stiffness, setup, replace_fn=lambda x: x * s)
        field, mask = _STIFFNESS_PARTS[self.part]
        mask = jnp.asarray(mask)
        # Row and column scaled by √s on the masked axes: diagonal entries by s.
        d = 1 + (jnp.sqrt(s) - 1) * mask
        return eqx.tree_at(lambda st: getattr(st.model, field), setup,
                           replace_fn=lambda K: d[:, None] * K * d[None, :])


class TensionScale(_LogScale):
    """Tension along the tendon = s × measured (friction at the actuator, a load
    cell's gain): one scale for every tendon (`tendon=None`) or for tendon `tendon`
    (0-based) alone. log s ~ N(log `mean`, `sigma`²)."""

    tendon: int | None = eqx.field(static=True)

    def __init__(self, sigma: float, *, tendon: int | None = None, mean: float = 1.0):
        _check_scale("TensionScale", sigma, mean)
        self.tendon = None if tendon is None else int(tendon)
        self.sigma, self.mean = float(sigma), float(mean)

    def names(self, model):
        return ("tension_scale",) if self.tendon is None else (f"tension_scale_{self.tendon + 1}",)

    def check(self, model):
        if self.tendon is not None and not 0 <= self.tendon < model.num_actuators:
            raise ValueError(f"TensionScale: tendon must be in 0..{model.num_actuators - 1}, got {self.tendon}")

    def apply(self, setup, u):
        s = jnp.exp(u[0])
        scale = setup.tension_scale * s if self.tendon is None else setup.tension_scale.at[self.tendon].multiply(s)
        return eqx.tree_at(lambda st: st.tension_scale, setup, scale)


class LoadTransmission(_LogScale):
    """The share s of a calibration log's known loads that reaches the robot (the
    setup's `load_transmission`: a weight over a pulley, logged as m g along the
    measured direction): log s ~ N(log `mean`, `sigma`²). Identifiable only from
    loaded configurations."""

    def __init__(self, sigma: float, *, mean: float = 1.0):
        _check_scale("LoadTransmission", sigma, mean)
        self.sigma, self.mean = float(sigma), float(mean)

    def names(self, model):
        return ("load_transmission",)

    def apply(self, setup, u):
        return eqx.tree_at(lambda st: st.load_transmission, setup, setup.load_transmission * jnp.exp(u[0]))


def _routing(model, tendon, who):
    tendons = getattr(model, "tendons", None)
    if tendons is None:
        raise ValueError(f"{who}: the {type(model).__name__} has no tendon routing (the spatial robot has)")
    if not 0 <= tendon < len(tendons):
        raise ValueError(f"{who}: tendon must be in 0..{len(tendons) - 1}, got {tendon}")
    routing = tendons[tendon].routing
    if not hasattr(routing, "offset"):
        raise ValueError(f"{who}: tendon {tendon}'s routing ({type(routing).__name__}) has no offset")
    return routing


class TendonAngle(AbstractParameter):
    """A tendon's angular position on the discs, shifted by δ (rad), δ ~ N(`mean`,
    `sigma`²): a straight tendon's offset rotated about the backbone, a helical
    tendon's phase advanced. `tendon` is 0-based."""

    tendon: int = eqx.field(static=True)
    sigma: float = eqx.field(static=True)
    mean: float = eqx.field(static=True)

    def __init__(self, tendon: int, sigma: float, *, mean: float = 0.0):
        _positive_sigma("TendonAngle", sigma)
        self.tendon, self.sigma, self.mean = int(tendon), float(sigma), float(mean)

    def dim(self, model):
        return 1

    def names(self, model):
        return (f"tendon{self.tendon + 1}_angle",)

    def prior_mean(self, setup):
        return jnp.full(1, self.mean)

    def prior_sigma(self, model):
        return jnp.full(1, self.sigma)

    def check(self, model):
        _routing(model, self.tendon, "TendonAngle")

    def apply(self, setup, u):
        k, d = self.tendon, u[0]
        routing = setup.model.tendons[k].routing
        if hasattr(routing, "phase"):
            return eqx.tree_at(lambda st: st.model.tendons[k].routing.phase, setup, replace_fn=lambda p: p + d)
        c, s = jnp.cos(d), jnp.sin(d)
        rot = jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])
        return eqx.tree_at(lambda st: st.model.tendons[k].routing.offset, setup, replace_fn=lambda xy: rot @ xy)


class TendonOffset(_LogScale):
    """A tendon's distance from the backbone, scaled by s: log s ~ N(log `mean`,
    `sigma`²). `tendon` is 0-based."""

    tendon: int = eqx.field(static=True)

    def __init__(self, tendon: int, sigma: float, *, mean: float = 1.0):
        _check_scale("TendonOffset", sigma, mean)
        self.tendon, self.sigma, self.mean = int(tendon), float(sigma), float(mean)

    def names(self, model):
        return (f"tendon{self.tendon + 1}_offset_scale",)

    def check(self, model):
        _routing(model, self.tendon, "TendonOffset")

    def apply(self, setup, u):
        s = jnp.exp(u[0])
        return eqx.tree_at(lambda st: st.model.tendons[self.tendon].routing.offset, setup,
                           replace_fn=lambda r: r * s)


class SensorFrame(AbstractParameter):
    r"""The sensor's frame: $R = R_0\,\mathrm{Exp}(\omega)$, $t = t_0 + v$ about the
    setup's nominal frame $(R_0, t_0)$, with $\omega \sim N(0, $ `rotation_sigma`²$)$
    (rad, per axis; one angle for a planar model) and $v \sim N(0,$
    `translation_sigma`²$)$ (m, per axis). The defaults (π rad, 1 m) leave the frame
    essentially unknown: `calibrate` then starts it from the data."""

    rotation_sigma: float = eqx.field(static=True)
    translation_sigma: float = eqx.field(static=True)

    def __init__(self, rotation_sigma: float = math.pi, translation_sigma: float = 1.0):
        _positive_sigma("SensorFrame: rotation", rotation_sigma)
        _positive_sigma("SensorFrame: translation", translation_sigma)
        self.rotation_sigma, self.translation_sigma = float(rotation_sigma), float(translation_sigma)

    def dim(self, model):
        return 3 if frame_dim(model) == 2 else 6

    def names(self, model):
        if frame_dim(model) == 2:
            return ("frame_angle", "frame_x", "frame_y")
        return ("frame_rx", "frame_ry", "frame_rz", "frame_x", "frame_y", "frame_z")

    def prior_mean(self, setup):
        return jnp.zeros(self.dim(setup.model))

    def prior_sigma(self, model):
        k = 1 if frame_dim(model) == 2 else 3
        return jnp.asarray([self.rotation_sigma] * k + [self.translation_sigma] * frame_dim(model))

    def apply(self, setup, u):
        D = setup.frame_translation.shape[0]
        k = 1 if D == 2 else 3
        if D == 2:
            c, s = jnp.cos(u[0]), jnp.sin(u[0])
            dR = jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])
        else:
            with standard_promotion():
                dR = jaxlie.SO3.exp(u[:3]).as_matrix()
        return eqx.tree_at(lambda st: (st.frame_rotation, st.frame_translation), setup,
                           (setup.frame_rotation @ dR, setup.frame_translation + u[k:]))

    def coordinates_of(self, setup: Setup, R, t) -> np.ndarray:
        """The coordinates u that put the frame at (R, t) (inverse of `apply`)."""
        R0, t0 = np.asarray(setup.frame_rotation), np.asarray(setup.frame_translation)
        dR = R0.T @ np.asarray(R)
        if dR.shape == (2, 2):
            rot = [math.atan2(dR[1, 0], dR[0, 0])]
        else:
            with standard_promotion():
                rot = list(np.asarray(jaxlie.SO3.from_matrix(jnp.asarray(dR)).log()))
        return np.asarray(rot + list(np.asarray(t) - t0))


def setup_at(setup: Setup, parameters: Sequence[AbstractParameter], u) -> Setup:
    """`setup` with the parameters' coordinates set to `u` (p,)."""
    k = 0
    for p in parameters:
        m = p.dim(setup.model)
        setup = p.apply(setup, u[k:k + m])
        k += m
    return setup
