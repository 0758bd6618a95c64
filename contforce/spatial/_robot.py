r"""The spatial tendon-driven continuum robot (Rucker & Webster, IEEE T-RO 2011)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._results import is_concrete, raise_if_failed
from .._model import AbstractForceModel, Linearization, Prediction
from .._spaces import SO3, Euclidean, ProductSpace
from . import _rod
from ._rod import Loads, RodData, SpatialRodSolution, SpatialSolver, vee
from ._tendons import Tendon, _concrete

DEFAULT_LENGTH = 0.242  # m, the paper's backbone
DEFAULT_RADIUS = 0.4e-3  # m (0.8 mm spring steel)
DEFAULT_YOUNGS_MODULUS = 210e9  # Pa
DEFAULT_POISSON_RATIO = 0.3
DEFAULT_OFFSET = 0.008  # m
LOADS = ("force", "wrench", "point")
SENSORS = ("tip-pose", "shape")
DEFAULT_DISCS = 10

_WHERE = "SpatialTendonRobot"


def _check_scalar(name, value, unit, *, positive=True, allow_zero=False):
    arr = _concrete(value)
    if arr is None:
        return
    if arr.shape != ():
        raise ValueError(f"{_WHERE}: {name} must be a scalar ({unit}), got shape {arr.shape}")
    if not np.isfinite(arr):
        raise ValueError(f"{_WHERE}: {name} must be finite ({unit}), got {float(arr)!r}")
    if positive and (arr < 0 or (arr == 0 and not allow_zero)):
        need = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{_WHERE}: {name} must be {need} ({unit}), got {float(arr)!r}")


def _check_vector(name, value, unit):
    arr = _concrete(value)
    if arr is None:
        return
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{_WHERE}: {name} must be a finite 3-vector ({unit}), got {arr.tolist()}")


def _stiffness(name, value, unit):
    K = jnp.asarray(value, dtype=float)
    if K.shape == (3,):
        K = jnp.diag(K)
    if K.shape != (3, 3):
        raise ValueError(f"{_WHERE}: {name} must be a (3,) diagonal or a (3, 3) matrix ({unit}), got shape {K.shape}")
    arr = _concrete(K)
    if arr is not None:
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{_WHERE}: {name} must be finite ({unit})")
        if not np.allclose(arr, arr.T, rtol=1e-12, atol=0) or np.min(np.linalg.eigvalsh(arr)) <= 0:
            raise ValueError(f"{_WHERE}: {name} must be symmetric positive definite ({unit}), got {arr.tolist()}")
    return K


def default_tendons(offset: float = DEFAULT_OFFSET) -> tuple[Tendon, ...]:
    """Four straight tendons at `offset` (m) and 0°, 90°, 180°, 270°, ending at the tip."""
    return tuple(Tendon.straight(offset, angle=k * math.pi / 2) for k in range(4))


def two_segment_tendons(length: float = DEFAULT_LENGTH, offset: float = DEFAULT_OFFSET) -> tuple[Tendon, ...]:
    """SPATIAL.md's two-segment robot: three tendons at 0°, 120°, 240° ending at L/2 and
    three at 60°, 180°, 300° ending at L."""
    first = [Tendon.straight(offset, angle=math.radians(a), end=length / 2) for a in (0, 120, 240)]
    second = [Tendon.straight(offset, angle=math.radians(a)) for a in (60, 180, 300)]
    return (*first, *second)


class SpatialTendonRobot(AbstractForceModel):
    r"""A spatial tendon-driven continuum robot: a Cosserat rod clamped at its base
    (along +z, SPATIAL.md section 1) and bent by tendons with general routing, each
    ending at its own arc length (Rucker & Webster, *Statics and Dynamics of Continuum
    Robots With General Tendon Routing and External Loading*, IEEE T-RO 27(6), 2011).

    The default is SPATIAL.md's robot: the paper's 0.242 m spring-steel backbone of
    0.8 mm diameter ($E$ = 210 GPa, ν = 0.3), Kirchhoff, four straight tendons at 8 mm
    and 0°, 90°, 180°, 270°, ending at the tip, no gravity.

    **Arguments:**

    - `length`: backbone length $L$ (m).
    - `radius`: a solid rod's radius (m); or `outer_radius` and `inner_radius` for a
        tube. Default 0.4 mm.
    - `youngs_modulus` $E$ (Pa); `shear_modulus` $G$ (Pa), or `poisson_ratio` ν for
        $G = E/2(1 + ν)$.
    - `K_se`, `K_bt`: the shear/extension and bending/torsion stiffness matrices
        ((3,) diagonals or (3, 3)); default diag(GA, GA, EA) and diag(EI, EI, GJ).
    - `tendons`: a sequence of `cf.Tendon`; their tensions (N, ≥ 0) are the actuators.
    - `kirchhoff`: True (default) for the inextensible, unshearable rod; False for the
        extensible, shearable Cosserat rod.
    - `density` (kg/m³) and `gravity` (m/s², world): the rod's own weight per unit
        length, ρ A g. `distributed_force` (N/m, world): any further uniform load.
    - `kink_forces`: include the push of the continuing tendons where another tendon
        ends (SPATIAL.md section 3; default True); False leaves it out, as the 2011
        model does.
    - `load`: the load the force-sensing layer estimates (`cf.AbstractForceModel`):
        `"force"` (tip force, 3; default), `"wrench"` (tip force and moment, 6) or
        `"point"` (a point force at arc length `load_at`, 3). `load_at` may also be a
        tuple of candidate arc lengths (the discs a load may hang from): the force then
        acts at `load_at[load_index]`, and models differing only in the (traced)
        `load_index` share one compiled program (`point_load_candidates`).
    - `load_direction` (3,): a known world direction of the force (`"force"` or
        `"point"`): the load is then its magnitude alone (1 component, N).
    - `sensor`: what is measured besides the tensions: `"tip-pose"` (default; the tip
        position and orientation) or `"shape"` (backbone positions at the arc lengths
        `sensor_at`, default the ten discs at L/10, 2L/10, …, L; with the tip
        orientation when `sensor_orientation`, default False). `sensor_orientation=False`
        with the tip-pose sensor measures the tip position alone; `sensor_at=()` with
        `sensor_orientation=True` the orientation alone.
    - `solver`: the `SpatialSolver`.

    As a force-sensing model its output is what the sensor measures: for the tip-pose
    sensor the tip pose on $\mathbb R^3 \times SO(3)$ (stored as position and a wxyz
    quaternion; tangent $[\delta p; \delta\phi]$ with $\delta R = \delta\phi^\wedge
    R$); for the shape sensor the K positions (3K), then the tip orientation if
    measured. Every array field may be traced (gradients with respect to the robot's
    parameters); the tendons' end points, the load's and the sensor's arc lengths are
    static.
    """

    length: Float[Array, ""]
    K_se: Float[Array, "3 3"]
    K_bt: Float[Array, "3 3"]
    area: Float[Array, ""]
    density: Float[Array, ""]
    gravity: Float[Array, "3"]
    distributed_force: Float[Array, "3"]
    tendons: tuple[Tendon, ...]
    outer_radius: Float[Array, ""] | None
    inner_radius: Float[Array, ""] | None
    youngs_modulus: Float[Array, ""] | None
    shear_modulus: Float[Array, ""] | None
    kirchhoff: bool = eqx.field(static=True)
    kink_forces: bool = eqx.field(static=True)
    load: str = eqx.field(static=True)
    load_at: float | tuple[float, ...] | None = eqx.field(static=True)
    load_index: Array
    load_direction: Float[Array, "3"] | None
    sensor: str = eqx.field(static=True)
    sensor_at: tuple[float, ...] | None = eqx.field(static=True)
    sensor_orientation: bool = eqx.field(static=True)
    length_hint: float = eqx.field(static=True)
    solver: SpatialSolver

    def __init__(
        self,
        length: ArrayLike = DEFAULT_LENGTH,
        radius: ArrayLike | None = None,
        *,
        outer_radius: ArrayLike | None = None,
        inner_radius: ArrayLike | None = None,
        youngs_modulus: ArrayLike | None = DEFAULT_YOUNGS_MODULUS,
        shear_modulus: ArrayLike | None = None,
        poisson_ratio: ArrayLike | None = None,
        K_se: ArrayLike | None = None,
        K_bt: ArrayLike | None = None,
        tendons: Sequence[Tendon] | None = None,
        kirchhoff: bool = True,
        density: ArrayLike = 0.0,
        gravity: ArrayLike = (0.0, 0.0, 0.0),
        distributed_force: ArrayLike = (0.0, 0.0, 0.0),
        kink_forces: bool = True,
        load: str = "force",
        load_at: float | Sequence[float] | None = None,
        load_direction: ArrayLike | None = None,
        sensor: str = "tip-pose",
        sensor_at: Sequence[float] | None = None,
        sensor_orientation: bool | None = None,
        solver: SpatialSolver | None = None,
    ):
        if solver is not None and not isinstance(solver, SpatialSolver):
            raise TypeError(f"{_WHERE}: solver must be a SpatialSolver, got {type(solver).__name__}")
        self.solver = SpatialSolver() if solver is None else solver
        _check_scalar("length", length, "m")
        self.length = jnp.asarray(length, dtype=float)
        concrete_length = _concrete(length)
        # Cross section.
        if radius is not None and (outer_radius is not None or inner_radius is not None):
            raise ValueError(f"{_WHERE}: give either radius (a solid rod) or outer_radius and inner_radius (a tube)")
        if outer_radius is None:
            outer_radius = DEFAULT_RADIUS if radius is None else radius
        inner_radius = 0.0 if inner_radius is None else inner_radius
        _check_scalar("outer_radius" if radius is None else "radius", outer_radius, "m")
        _check_scalar("inner_radius", inner_radius, "m", allow_zero=True)
        ro, ri = _concrete(outer_radius), _concrete(inner_radius)
        if ro is not None and ri is not None and ri >= ro:
            raise ValueError(f"{_WHERE}: inner_radius ({float(ri)}) must be smaller than outer_radius ({float(ro)}) m")
        self.outer_radius = jnp.asarray(outer_radius, dtype=float)
        self.inner_radius = jnp.asarray(inner_radius, dtype=float)
        ro, ri = self.outer_radius, self.inner_radius
        self.area = jnp.pi * (ro**2 - ri**2)
        second_moment = jnp.pi * (ro**4 - ri**4) / 4
        # Material and stiffness.
        if youngs_modulus is not None:
            _check_scalar("youngs_modulus", youngs_modulus, "Pa")
            E = jnp.asarray(youngs_modulus, dtype=float)
        else:
            E = None
        if shear_modulus is not None and poisson_ratio is not None:
            raise ValueError(f"{_WHERE}: give shear_modulus or poisson_ratio, not both")
        if shear_modulus is not None:
            _check_scalar("shear_modulus", shear_modulus, "Pa")
            G = jnp.asarray(shear_modulus, dtype=float)
        elif E is not None:
            nu = DEFAULT_POISSON_RATIO if poisson_ratio is None else poisson_ratio
            _check_scalar("poisson_ratio", nu, "1")
            nu_c = _concrete(nu)
            if nu_c is not None and nu_c >= 0.5:
                raise ValueError(f"{_WHERE}: poisson_ratio must lie in (0, 0.5), got {float(nu_c)!r}")
            G = E / (2 * (1 + jnp.asarray(nu, dtype=float)))
        else:
            G = None
        self.youngs_modulus, self.shear_modulus = E, G
        if K_se is None or K_bt is None:
            if E is None or G is None:
                raise ValueError(f"{_WHERE}: give youngs_modulus (and shear_modulus or poisson_ratio), or K_se and K_bt")
        if K_se is None:
            K_se = jnp.stack([G * self.area, G * self.area, E * self.area])
        if K_bt is None:
            K_bt = jnp.stack([E * second_moment, E * second_moment, 2 * G * second_moment])
        self.K_se = _stiffness("K_se", K_se, "N")
        self.K_bt = _stiffness("K_bt", K_bt, "N m^2")
        # Loads carried by the robot.
        _check_scalar("density", density, "kg/m^3", allow_zero=True)
        _check_vector("gravity", gravity, "m/s^2")
        _check_vector("distributed_force", distributed_force, "N/m")
        self.density = jnp.asarray(density, dtype=float)
        self.gravity = jnp.asarray(gravity, dtype=float)
        self.distributed_force = jnp.asarray(distributed_force, dtype=float)
        # Tendons.
        tendons = default_tendons() if tendons is None else tuple(tendons)
        if not tendons:
            raise ValueError(f"{_WHERE}: tendons must not be empty")
        for k, t in enumerate(tendons):
            if not isinstance(t, Tendon):
                raise TypeError(f"{_WHERE}: tendons[{k}] must be a cf.Tendon, got {type(t).__name__}")
        self.tendons = tendons
        positions = [t.end for t in tendons if t.end is not None]
        if concrete_length is not None:
            L = float(concrete_length)
            for k, t in enumerate(tendons):
                if t.end is not None and t.end > L * (1 + 1e-12):
                    raise ValueError(f"{_WHERE}: tendons[{k}].end = {t.end} m lies beyond the length {L} m")
            self.length_hint = L
        else:  # a traced length: the furthest static position stands in for it
            if load_at is not None:
                positions.extend(np.atleast_1d(np.asarray(load_at, dtype=float)).tolist())
            positions.extend(sensor_at or ())
            self.length_hint = max(positions, default=1.0)
        self.kirchhoff = bool(kirchhoff)
        self.kink_forces = bool(kink_forces)
        self.load, self.load_at, self.load_direction = _check_load(self, load, load_at, load_direction)
        self.load_index = jnp.asarray(0)
        self.sensor, self.sensor_at, self.sensor_orientation = _check_sensor(
            self, sensor, sensor_at, sensor_orientation)

    # ----------------------------------------------------------------------------------
    # Internals

    def without_solver(self) -> SpatialTendonRobot:
        return eqx.tree_at(lambda r: r.solver, self, None, is_leaf=lambda x: x is None)

    def rod_data(self) -> RodData:
        return RodData(
            K_se=self.K_se,
            K_bt=self.K_bt,
            K_se_inv=_rod._xinv3(self.K_se),
            K_bt_inv=_rod._xinv3(self.K_bt),
            routings=tuple(t.routing for t in self.tendons),
            kirchhoff=self.kirchhoff,
        )

    @property
    def weight_per_length(self) -> Float[Array, "3"]:
        """ρ A g + the distributed force (N/m, world)."""
        return self.density * self.area * self.gravity + self.distributed_force

    @property
    def num_tendons(self) -> int:
        return len(self.tendons)

    def _check_position(self, name, s):
        s = float(s)
        if not math.isfinite(s) or s <= 0 or s > self.length_hint * (1 + 1e-12):
            raise ValueError(f"{_WHERE}: {name} must be an arc length in (0, {self.length_hint}] m, got {s!r}")
        return s

    # ----------------------------------------------------------------------------------
    # Solving

    def solve(
        self,
        tensions: ArrayLike,
        force: ArrayLike | None = None,
        moment: ArrayLike | None = None,
        *,
        point_forces: Sequence[tuple[float, ArrayLike]] = (),
        guess: ArrayLike | None = None,
        sample_at: Sequence[float] | None = None,
        throw: bool = False,
    ) -> SpatialRodSolution:
        """Solve the boundary-value problem by shooting on the base wrench.

        **Arguments:**

        - `tensions` (n,): tendon tensions (N).
        - `force`, `moment` (3,): tip force (N) and moment (N m), world frame; default 0.
        - `point_forces`: `(s, P)` pairs, a force P (3,) (N, world) on the centreline at
            arc length s (m, static).
        - `guess` (6,): a warm start for the base wrench; default the global balance on
            the unloaded shape.
        - `sample_at`: arc lengths (m, static) at which to return the backbone's
            positions and frames.
        - `throw`: raise (also inside jit) when the solve fails; by default read
            `result` (the pose is then NaN, never a wrong number).
        """
        tensions, force, moment = _check_loads(self, tensions, force, moment)
        loads = [(self._check_position("point_forces arc length", s), P) for s, P in point_forces]
        samples = tuple(self._check_position("sample_at", s) for s in (sample_at or ()))
        # No guess travels as NaNs (one compiled program for both).
        guess = jnp.full(6, jnp.nan) if guess is None else guess
        if throw and is_concrete(self, tensions, force, moment, loads, guess):
            # Eager: the throw=False program (one compiled program for both), then raise.
            sol = _solve(self, tensions, force, moment, tuple(loads), guess, samples, False)
            raise_if_failed(sol.result)
            return sol
        return _solve(self, tensions, force, moment, tuple(loads), guess, samples, throw)

    def tip_pose(self, tensions, force=None, moment=None, *, throw: bool = True, **kwargs):
        """The tip pose `(p, R)`: position (3,) and rotation (3, 3), world <- body.
        Raises on a failed solve unless `throw=False` (then NaN)."""
        sol = self.solve(tensions, force, moment, throw=throw, **kwargs)
        return sol.position, sol.rotation

    def backbone(self, tensions, force=None, moment=None, *, at: Sequence[float], throw: bool = True, **kwargs):
        """Positions (K, 3) and frames (K, 3, 3) of the backbone at arc lengths `at` (m)."""
        sol = self.solve(tensions, force, moment, sample_at=at, throw=throw, **kwargs)
        return sol.positions, sol.rotations

    def tip_pose_and_jacobians(self, tensions, force=None, moment=None, *, load: str = "force",
                               throw: bool = False):
        """`(p, R, J, C, solution)` from one forward-mode pass: J = ∂[p; φ]/∂τ (6, n) and
        C = ∂[p; φ]/∂(load) (6, 3) for `load="force"`, (6, 6) with columns [F; M] for
        `load="wrench"`; rows in the tangent [δp; δφ], δR = δφ^ R."""
        if load not in ("force", "wrench"):
            raise ValueError(f"{_WHERE}.jacobians: load must be 'force' or 'wrench', got {load!r}")
        tensions, force, moment = _check_loads(self, tensions, force, moment)
        robot = self.estimating(load)
        args = ((tensions, jnp.concatenate([force, moment]), jnp.zeros_like(moment)) if load == "wrench"
                else (tensions, force, moment))
        if throw and is_concrete(robot, args):
            # Eager: the throw=False program (one compiled program for both), then raise.
            out = _pose_jacobians(robot, *args, False)
            raise_if_failed(out[-1].result)
            return out
        return _pose_jacobians(robot, *args, throw)

    def jacobians(self, tensions, force=None, moment=None, *, load: str = "force", throw: bool = True):
        """`(J, C)`: see `tip_pose_and_jacobians`. Raises on a failed solve unless
        `throw=False` (then NaN)."""
        _, _, J, C, _ = self.tip_pose_and_jacobians(tensions, force, moment, load=load, throw=throw)
        return J, C

    def estimating(self, load: str, load_at: float | Sequence[float] | None = None, *,
                   direction: ArrayLike | None = None, index: ArrayLike = 0) -> SpatialTendonRobot:
        """This robot as a force-sensing model of another `load` ("force", "wrench", or
        "point" at `load_at`; with a known world `direction`, its magnitude alone; with
        candidate arc lengths `load_at`, the one at `index`): the same robot and
        sensor, the filters estimating something else."""
        load, load_at, direction = _check_load(self, load, load_at, direction)
        return self._replace(load=load, load_at=load_at, load_direction=direction,
                             load_index=jnp.asarray(index))

    def point_load_candidates(self, at: Sequence[float] | None = None, *,
                              direction: ArrayLike | None = None) -> list[SpatialTendonRobot]:
        """One model per candidate arc length of a point force (default the discs 3…10
        of ten, SPATIAL.md's disc load), all of one structure (they differ only in the
        traced `load_index`), so `cf.compare_models` runs them as one vmapped program."""
        if at is None:
            at = self.disc_positions()[2:]
        at = tuple(at)
        return [self.estimating("point", at, direction=direction, index=k) for k in range(len(at))]

    def disc_positions(self, num_discs: int = DEFAULT_DISCS) -> tuple[float, ...]:
        """Arc lengths k L / num_discs, k = 1…num_discs (m): evenly spaced discs, the
        last at the tip."""
        if int(num_discs) < 1:
            raise ValueError(f"{_WHERE}: num_discs must be >= 1, got {num_discs!r}")
        L = self.length_hint
        return tuple(L * (k + 1) / num_discs for k in range(int(num_discs)))

    def measuring(self, sensor: str = "tip-pose", at: Sequence[float] | None = None,
                  orientation: bool | None = None) -> SpatialTendonRobot:
        """This robot with another sensor (see the class docstring): the same robot and
        load, the measurement model changed."""
        sensor, at, orientation = _check_sensor(self, sensor, at, orientation)
        return self._replace(sensor=sensor, sensor_at=at, sensor_orientation=orientation)

    def _replace(self, **changes) -> SpatialTendonRobot:
        new = object.__new__(type(self))
        for f in dataclasses.fields(self):
            object.__setattr__(new, f.name, changes.get(f.name, getattr(self, f.name)))
        return new

    # ----------------------------------------------------------------------------------
    # The model interface

    @property
    def num_actuators(self) -> int:
        return self.num_tendons

    @property
    def load_dim(self) -> int:
        if self.load_direction is not None:
            return 1
        return 6 if self.load == "wrench" else 3

    @property
    def load_names(self) -> tuple[str, ...]:
        if self.load_direction is not None:
            return ("F",)
        names = ("Fx", "Fy", "Fz")
        return names + ("Mx", "My", "Mz") if self.load == "wrench" else names

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return tuple(f"T{i + 1}" for i in range(self.num_tendons))

    @property
    def output_space(self) -> ProductSpace:
        if self.sensor == "tip-pose":
            position = Euclidean(("x", "y", "z"))
            return ProductSpace(position, SO3()) if self.sensor_orientation else ProductSpace(position)
        names = tuple(f"{a}{k + 1}" for k in range(len(self.sensor_at)) for a in "xyz")
        parts = [Euclidean(names)] if names else []
        return ProductSpace(*parts, SO3()) if self.sensor_orientation else ProductSpace(*parts)

    def loads_of(self, load_vector):
        """`(force, moment, point_forces)` of the estimated load vector."""
        zero = jnp.zeros(3, dtype=load_vector.dtype)
        if self.load_direction is not None:
            load_vector = load_vector[0] * self.load_direction.astype(load_vector.dtype)
        if self.load == "wrench":
            return load_vector[:3], load_vector[3:], ()
        if self.load == "point":
            if isinstance(self.load_at, tuple):
                return zero, zero, tuple((s, jnp.where(self.load_index == k, load_vector, zero))
                                         for k, s in enumerate(self.load_at))
            return zero, zero, ((self.load_at, load_vector),)
        return load_vector, zero, ()

    def predict(self, actuation, load) -> Prediction:
        """What the sensor measures (see `output_space`) and the solve's result, never
        raising."""
        force, moment, points = self.loads_of(jnp.asarray(load, dtype=float))
        sol = self.solve(actuation, force, moment, point_forces=points, sample_at=self._samples())
        return Prediction(self._output_value(sol.position, sol.positions, sol.rotation), sol.result)

    def linearize(self, actuation, load) -> Linearization:
        """The sensor's output, J and C from one forward-mode pass, never raising."""
        actuation = jnp.asarray(actuation, dtype=float)
        load = jnp.asarray(load, dtype=float)
        if self.sensor == "tip-pose" and self.sensor_orientation:
            p, R, J, C, sol = _pose_jacobians(self, actuation, load, jnp.zeros(3, load.dtype), False)
            return Linearization(_pose_value(p, R), J, C, sol.result)
        value, J, C, result = _sensor_jacobians(self, actuation, load)
        return Linearization(value, J, C, result)

    def _samples(self):
        return self.sensor_at if self.sensor == "shape" and self.sensor_at else None

    def _output_value(self, position, positions, rotation):
        parts = [position] if self.sensor == "tip-pose" else ([positions.reshape(-1)] if self.sensor_at else [])
        if self.sensor_orientation:
            parts.append(jaxlie.SO3.from_matrix(rotation).wxyz)
        return jnp.concatenate(parts)


def _check_load(robot, load, load_at, direction):
    if load not in LOADS:
        raise ValueError(f"{_WHERE}: load must be one of {LOADS}, got {load!r}")
    if (load == "point") != (load_at is not None):
        raise ValueError(f"{_WHERE}: load_at (m) is given exactly when load='point'")
    if load_at is not None:
        if isinstance(load_at, (list, tuple, np.ndarray)):
            load_at = tuple(robot._check_position("load_at", s) for s in load_at)
            if not load_at:
                raise ValueError(f"{_WHERE}: load_at must list at least one candidate arc length")
        else:
            load_at = robot._check_position("load_at", load_at)
    if direction is not None:
        if load == "wrench":
            raise ValueError(f"{_WHERE}: a load direction applies to a force (load='force' or 'point'), not a wrench")
        direction = jnp.asarray(direction, dtype=float)
        if direction.shape != (3,):
            raise ValueError(f"{_WHERE}: load_direction must have shape (3,) (world), got shape {direction.shape}")
        arr = _concrete(direction)
        if arr is not None:
            norm = float(np.linalg.norm(arr))
            if not math.isfinite(norm) or norm == 0:
                raise ValueError(f"{_WHERE}: load_direction must be a finite non-zero vector, got {arr.tolist()}")
        direction = direction / jnp.linalg.norm(direction)
    return load, load_at, direction


def _check_sensor(robot, sensor, at, orientation):
    if sensor not in SENSORS:
        raise ValueError(f"{_WHERE}: sensor must be one of {SENSORS}, got {sensor!r}")
    if sensor == "tip-pose":
        if at is not None:
            raise ValueError(f"{_WHERE}: sensor_at is for sensor='shape' (the tip-pose sensor measures the tip)")
        return sensor, None, True if orientation is None else bool(orientation)
    at = robot.disc_positions() if at is None else tuple(robot._check_position("sensor_at", s) for s in at)
    orientation = False if orientation is None else bool(orientation)
    if not at and not orientation:
        raise ValueError(f"{_WHERE}: the shape sensor must measure some positions (sensor_at) or the orientation")
    return sensor, at, orientation


def _pose_value(p, R):
    return jnp.concatenate([p, jaxlie.SO3.from_matrix(R).wxyz])


def _check_loads(robot, tensions, force, moment):
    dtype = jnp.result_type(float)
    tensions = jnp.asarray(tensions, dtype=dtype)
    n = robot.num_tendons
    if tensions.shape != (n,):
        raise ValueError(f"tensions must have shape ({n},) (one tension per tendon, N), got shape {tensions.shape}; "
                         "use jax.vmap for batches")
    arr = _concrete(tensions)
    if arr is not None and (not np.all(np.isfinite(arr)) or np.any(arr < 0)):
        raise ValueError(f"tensions must be finite and non-negative (N), got {arr.tolist()}")
    out = []
    for name, x in (("force", force), ("moment", moment)):
        x = jnp.zeros(3, dtype) if x is None else jnp.asarray(x, dtype=dtype)
        if x.shape != (3,):
            raise ValueError(f"{name} must have shape (3,) (world frame), got shape {x.shape}; use jax.vmap for batches")
        arr = _concrete(x)
        if arr is not None and not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr.tolist()}")
        out.append(x)
    return tensions, out[0], out[1]


@eqx.filter_jit
def _solve(robot, tensions, force, moment, point_forces, guess, sample_at, throw):
    tensions, force, moment = _check_loads(robot, tensions, force, moment)
    dtype = tensions.dtype
    points = []
    for s, P in point_forces:
        P = jnp.asarray(P, dtype=dtype)
        if P.shape != (3,):
            raise ValueError(f"a point force must have shape (3,) (N, world), got shape {P.shape}")
        points.append(P)
    pieces = _rod.layout(tuple(t.end for t in robot.tendons), robot.length_hint,
                         tuple(s for s, _ in point_forces), sample_at, robot.solver)
    loads = Loads(force, moment, tuple(points), robot.weight_per_length.astype(dtype))
    guess = jnp.asarray(guess, dtype=dtype)
    if guess.shape != (6,):
        raise ValueError(f"guess must be a base wrench of shape (6,), got shape {guess.shape}")
    s = jnp.asarray(sample_at, dtype=dtype) if sample_at else None
    return _rod.solve(robot, tensions, loads, pieces, guess=guess, num_samples=len(sample_at),
                      sample_s=s, throw=throw)


@eqx.filter_jit
def _pose_jacobians(robot, tensions, load, extra_moment, throw):
    """The tip pose and its tangent-space Jacobians in the tensions and the robot's
    estimated `load` (plus a fixed tip moment), from one `jax.jacfwd` pass."""

    def pose(t, f):
        force, moment, points = robot.loads_of(f)
        sol = robot.solve(t, force, moment + extra_moment, point_forces=points, throw=throw)
        return (sol.position, sol.rotation), sol

    ((dp_t, dp_f), (dR_t, dR_f)), sol = jax.jacfwd(pose, argnums=(0, 1), has_aux=True)(tensions, load)
    p, R = sol.position, sol.rotation
    return p, R, _rod.pose_tangent(p, R, dp_t, dR_t), _rod.pose_tangent(p, R, dp_f, dR_f), sol


@eqx.filter_jit
def _sensor_jacobians(robot, tensions, load):
    """The sensor's output and its tangent-space Jacobians (positions, then the tip
    orientation's δφ) from one `jax.jacfwd` pass."""

    def out(t, f):
        force, moment, points = robot.loads_of(f)
        sol = robot.solve(t, force, moment, point_forces=points, sample_at=robot._samples())
        pts = sol.position if robot.sensor == "tip-pose" else (
            sol.positions.reshape(-1) if robot.sensor_at else jnp.zeros(0, t.dtype))
        return (pts, sol.rotation), sol

    ((dp_t, dp_f), (dR_t, dR_f)), sol = jax.jacfwd(out, argnums=(0, 1), has_aux=True)(tensions, load)

    def tangent(dp, dR):
        if not robot.sensor_orientation:
            return dp
        dphi = jax.vmap(lambda W: vee(W @ sol.rotation.T), in_axes=2, out_axes=1)(dR)
        return jnp.concatenate([dp, dphi], axis=0)

    value = robot._output_value(sol.position, sol.positions, sol.rotation)
    return value, tangent(dp_t, dR_t), tangent(dp_f, dR_f), sol.result
