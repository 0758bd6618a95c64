r"""The spatial tendon-driven continuum robot (Rucker & Webster, IEEE T-RO 2011)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import jaxlie
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..core import AbstractForceModel, Linearization, Prediction, ProductSpace, concrete, standard_promotion
from ..numerics import Stability, call_with_throw, inv3
from ._checks import WHERE as _WHERE, check_loads as _check_loads, check_scalar as _check_scalar
from ._checks import check_disc_friction as _check_disc_friction, check_discs as _check_discs
from ._checks import check_tendons, check_vector as _check_vector, cross_section, material
from ._checks import stiffness as _stiffness
from ._loads import AbstractLoad, CandidatePointForce, ForceDensity, KnownDirection, PointForce, make_load
from ._rod import RodData
from ._solve import SpatialRodSolution, pose_jacobians as _pose_jacobians, result_of as _result
from ._solve import sensor_jacobians as _sensor_jacobians, solve_checked as _solve
from ._solve import stability_checked as _stability
from ._sensors import AbstractSensor, ShapeSensor, TipPoseSensor
from ._solver import SpatialSolver
from ._tendons import DEFAULT_LENGTH, Tendon, default_tendons

DEFAULT_RADIUS = 0.4e-3  # m (0.8 mm spring steel)
DEFAULT_YOUNGS_MODULUS = 210e9  # Pa
DEFAULT_POISSON_RATIO = 0.3
DEFAULT_DISCS = 10

class SpatialTendonRobot(AbstractForceModel):
    r"""A spatial tendon-driven continuum robot: a Cosserat rod clamped at its base
    (along +z) and bent by tendons with general routing, each
    ending at its own arc length (Rucker & Webster, *Statics and Dynamics of Continuum
    Robots With General Tendon Routing and External Loading*, IEEE T-RO 27(6), 2011).

    The default robot: the paper's 0.242 m spring-steel backbone of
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
    - `precurvature` $u^*$ (1/m, body frame, (3,)): the backbone's residual curvature
        and twist where it is free of load, $m = R K_{bt}(u - u^*)$; default zero (a
        straight rod). The unloaded, unactuated robot is then a helix of curvature
        $u^*$.
    - `discs`: the spacer discs the tendons run through, their arc lengths (m,
        static) or a count k (k evenly spaced discs, L/k … L); default none. At each
        disc a tendon passing it loses tension to friction at its guide, keeping
        $e^{-\mu}$ of it (`disc_friction` μ, a scalar or one per tendon, default 0;
        μ = 0.04 ≈ 4 % per disc, capstan-like), the drop pulling on the disc along the
        tendon; each disc weighs `disc_mass` (kg, default 0) under `gravity`.
    - `kink_forces`: include the push of the continuing tendons where another tendon
        ends (default True); False leaves it out, as the 2011
        model does.
    - `load`: the load the force-sensing layer estimates, a load strategy
        (`cf.spatial.TipForce()`, the default; `TipWrench()`; `PointForce(at)`;
        `CandidatePointForce(at, index)`; `KnownDirection(force, direction)`;
        `DistributedForce(centres, width)`) or, as a convenience, its name: `"force"`
        (tip force, 3), `"wrench"` (tip force and moment, 6), `"point"` (a point force
        at arc length `load_at`, 3; a tuple of candidate arc lengths gives a
        `CandidatePointForce`) or `"distributed"` (a force density on Gaussians
        centred at `load_at`, of width `load_width`, 3 per centre); with
        `load_direction` (3,), a known world direction of the force, the load being
        its magnitude.
    - `sensor`: what is measured besides the tensions, a sensor strategy
        (`cf.spatial.TipPoseSensor(orientation=True)`, the default, or
        `ShapeSensor(at, orientation=False)`) or its name: `"tip-pose"` or `"shape"`
        (backbone positions at `sensor_at`, default the ten discs L/10 … L), with
        the tip orientation when `sensor_orientation` (default: tip-pose yes, shape
        no).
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
    precurvature: Float[Array, "3"]
    discs: tuple[float, ...] = eqx.field(static=True)
    disc_friction: Float[Array, " n"]
    disc_mass: Float[Array, ""]
    tendons: tuple[Tendon, ...]
    outer_radius: Float[Array, ""] | None
    inner_radius: Float[Array, ""] | None
    youngs_modulus: Float[Array, ""] | None
    shear_modulus: Float[Array, ""] | None
    kirchhoff: bool = eqx.field(static=True)
    kink_forces: bool = eqx.field(static=True)
    load: AbstractLoad
    sensor: AbstractSensor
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
        precurvature: ArrayLike = (0.0, 0.0, 0.0),
        discs: int | Sequence[float] | None = None,
        disc_friction: ArrayLike = 0.0,
        disc_mass: ArrayLike = 0.0,
        kink_forces: bool = True,
        load: str | AbstractLoad = "force",
        load_at: float | Sequence[float] | None = None,
        load_direction: ArrayLike | None = None,
        load_width: float | None = None,
        sensor: str | AbstractSensor = "tip-pose",
        sensor_at: Sequence[float] | None = None,
        sensor_orientation: bool | None = None,
        solver: SpatialSolver | None = None,
    ):
        if solver is not None and not isinstance(solver, SpatialSolver):
            raise TypeError(f"{_WHERE}: solver must be a SpatialSolver, got {type(solver).__name__}")
        self.solver = SpatialSolver() if solver is None else solver
        _check_scalar("length", length, "m")
        self.length = jnp.asarray(length, dtype=float)
        concrete_length = concrete(length)
        # Cross section.
        self.outer_radius, self.inner_radius, self.area, second_moment = cross_section(
            radius, outer_radius, inner_radius, DEFAULT_RADIUS)
        E, G = material(youngs_modulus, shear_modulus, poisson_ratio, DEFAULT_POISSON_RATIO)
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
        _check_scalar("density", density, "kg/m^3", allow_zero=True)  # the loads carried by the robot
        vectors = (("gravity", gravity, "m/s^2"), ("distributed_force", distributed_force, "N/m"),
                   ("precurvature", precurvature, "1/m"))
        for name, value, unit in vectors:
            _check_vector(name, value, unit)
        self.density = jnp.asarray(density, dtype=float)
        self.gravity, self.distributed_force, self.precurvature = (jnp.asarray(v, dtype=float) for _, v, _ in vectors)
        # Tendons.
        tendons = check_tendons(default_tendons() if tendons is None else tuple(tendons))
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
        self.discs = _check_discs(discs, self.length_hint)
        self.disc_friction = _check_disc_friction(disc_friction, len(tendons))
        _check_scalar("disc_mass", disc_mass, "kg", allow_zero=True)
        self.disc_mass = jnp.asarray(disc_mass, dtype=float)
        self.kirchhoff, self.kink_forces = bool(kirchhoff), bool(kink_forces)
        self.load = _check_load(self, make_load(load, load_at, load_direction, width=load_width))
        self.sensor = _make_sensor(self, sensor, sensor_at, sensor_orientation)

    # ----------------------------------------------------------------------------------
    # Internals

    def without_solver(self) -> SpatialTendonRobot:
        return eqx.tree_at(lambda r: r.solver, self, None, is_leaf=lambda x: x is None)

    def rod_data(self) -> RodData:
        return RodData(
            K_se=self.K_se,
            K_bt=self.K_bt,
            K_se_inv=inv3(self.K_se),
            K_bt_inv=inv3(self.K_bt),
            u_star=self.precurvature,
            routings=tuple(t.routing for t in self.tendons),
            kirchhoff=self.kirchhoff,
        )

    def __repr__(self) -> str:
        """The robot with its parameters' values (SI), not only their shapes."""
        return eqx.tree_pformat(self, short_arrays=False)

    @property
    def weight_per_length(self) -> Float[Array, "3"]:
        """ρ A g + the distributed force (N/m, world)."""
        return self.density * self.area * self.gravity + self.distributed_force

    @property
    def num_tendons(self) -> int:
        return len(self.tendons)

    @property
    def disc_weight(self) -> Float[Array, "3"]:
        """One disc's weight, m g (N, world)."""
        return self.disc_mass * self.gravity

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
        density: ForceDensity | None = None,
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
        - `density`: a `cf.spatial.ForceDensity`, a force per unit length along the
            backbone (N/m, world) on top of the robot's own.
        - `throw`: raise (also inside jit) when the solve fails; by default read
            `result` (the pose is then NaN, never a wrong number).
        """
        tensions, force, moment = _check_loads(self, tensions, force, moment)
        loads = [(self._check_position("point_forces arc length", s), P) for s, P in point_forces]
        samples = tuple(self._check_position("sample_at", s) for s in (sample_at or ()))
        # No guess travels as NaNs, and every guess as a strongly typed float array: one
        # compiled program for all of them.
        guess = jnp.full(6, jnp.nan, dtype=float) if guess is None else jnp.asarray(guess, dtype=float)
        _check_density(density)
        return call_with_throw(_solve, self, tensions, force, moment, tuple(loads), guess, samples, density,
                               throw=throw, result_of=_result)

    def stability(self, tensions: ArrayLike, force: ArrayLike | None = None, moment: ArrayLike | None = None, *,
                  point_forces: Sequence[tuple[float, ArrayLike]] = (), guess: ArrayLike | None = None,
                  density: ForceDensity | None = None) -> Stability:
        """The elastic stability of the equilibrium `solve` finds (same arguments): the
        conjugate-point test (`cf.ConjugatePointTest`) at the base and after every
        integration step, whatever the robot's `solver.stability`; a `cf.Stability`."""
        tensions, force, moment = _check_loads(self, tensions, force, moment)
        loads = tuple((self._check_position("point_forces arc length", s), P) for s, P in point_forces)
        guess = jnp.full(6, jnp.nan, dtype=float) if guess is None else jnp.asarray(guess, dtype=float)
        _check_density(density)
        return _stability(self, tensions, force, moment, loads, guess, density)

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
        return call_with_throw(_pose_jacobians, robot, *args, throw=throw, result_of=lambda out: _result(out[-1]))

    def jacobians(self, tensions, force=None, moment=None, *, load: str = "force", throw: bool = True):
        """`(J, C)`: see `tip_pose_and_jacobians`. Raises on a failed solve unless
        `throw=False` (then NaN)."""
        _, _, J, C, _ = self.tip_pose_and_jacobians(tensions, force, moment, load=load, throw=throw)
        return J, C

    def estimating(self, load: str | AbstractLoad, load_at: float | Sequence[float] | None = None, *,
                   direction: ArrayLike | None = None, index: ArrayLike = 0) -> SpatialTendonRobot:
        """This robot as a force-sensing model of another `load` (a load strategy, or
        the constructor's convenience form: "force", "wrench", or "point" at `load_at`;
        with a known world `direction`, its magnitude alone; with candidate arc lengths
        `load_at`, the one at `index`): the same robot and sensor, the filters
        estimating something else."""
        return self._replace(load=_check_load(self, make_load(load, load_at, direction, index)))

    def point_load_candidates(self, at: Sequence[float] | None = None, *,
                              direction: ArrayLike | None = None) -> list[SpatialTendonRobot]:
        """One model per candidate arc length of a point force (default the discs 3…10
        of ten, the disc load), all of one structure (they differ only in the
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

    def measuring(self, sensor: str | AbstractSensor = "tip-pose", at: Sequence[float] | None = None,
                  orientation: bool | None = None) -> SpatialTendonRobot:
        """This robot with another sensor (a sensor strategy, or the constructor's
        convenience form; see the class docstring): the same robot and load, the
        measurement model changed."""
        return self._replace(sensor=_make_sensor(self, sensor, at, orientation))

    @property
    def load_at(self) -> float | tuple[float, ...] | None:
        """The arc length of a point load (a tuple for candidates), else None."""
        load = self.load.force if isinstance(self.load, KnownDirection) else self.load
        return load.at if isinstance(load, (PointForce, CandidatePointForce)) else None

    @property
    def load_direction(self) -> Float[Array, "3"] | None:
        """The known world direction of the load (unit), else None."""
        return self.load.direction if isinstance(self.load, KnownDirection) else None

    @property
    def load_index(self) -> Array:
        """The index of the candidate a `CandidatePointForce` acts at (0 otherwise)."""
        load = self.load.force if isinstance(self.load, KnownDirection) else self.load
        return load.index if isinstance(load, CandidatePointForce) else jnp.asarray(0)

    @property
    def sensor_at(self) -> tuple[float, ...] | None:
        """The shape sensor's arc lengths (None for the tip-pose sensor)."""
        return self.sensor.at if isinstance(self.sensor, ShapeSensor) else None

    @property
    def sensor_orientation(self) -> bool:
        """Whether the sensor measures the tip orientation."""
        return self.sensor.orientation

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
        return self.load.dim

    @property
    def load_names(self) -> tuple[str, ...]:
        return self.load.names

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return tuple(f"T{i + 1}" for i in range(self.num_tendons))

    @property
    def output_space(self) -> ProductSpace:
        return self.sensor.output_space()

    def loads_of(self, load_vector):
        """`(force, moment, point_forces)` of the estimated load vector."""
        return self.load.apply(load_vector)

    def predict(self, actuation, load) -> Prediction:
        """What the sensor measures (see `output_space`) and the solve's result, never
        raising."""
        load = jnp.asarray(load, dtype=float)
        force, moment, points = self.loads_of(load)
        sol = self.solve(actuation, force, moment, point_forces=points, sample_at=self.sensor.sample_at(),
                         density=self.load.density(load))
        return Prediction(self.sensor.value(sol), sol.result)

    def linearize(self, actuation, load) -> Linearization:
        """The sensor's output, J and C from one forward-mode pass, never raising."""
        actuation = jnp.asarray(actuation, dtype=float)
        load = jnp.asarray(load, dtype=float)
        if isinstance(self.sensor, TipPoseSensor) and self.sensor.orientation:
            p, R, J, C, sol = _pose_jacobians(self, actuation, load, jnp.zeros(3, load.dtype))
            return Linearization(_pose_value(p, R), J, C, sol.result)
        value, J, C, result = _sensor_jacobians(self, actuation, load)
        return Linearization(value, J, C, result)


def _check_density(density) -> None:
    if density is not None and not isinstance(density, ForceDensity):
        raise TypeError(f"{_WHERE}: density must be a contforce.spatial.ForceDensity, got {type(density).__name__}")


def _check_load(robot, load: AbstractLoad) -> AbstractLoad:
    """The load with its arc lengths checked against the robot's length."""
    for s in load.arc_lengths():
        robot._check_position("load_at", s)
    return load


def _make_sensor(robot, sensor, at, orientation) -> AbstractSensor:
    """The sensor strategy of the constructor's keywords (or `sensor` itself), its
    arc lengths checked against the robot's length."""
    if isinstance(sensor, AbstractSensor):
        if at is not None or orientation is not None:
            raise ValueError(f"{_WHERE}: give sensor_at and sensor_orientation inside a sensor object, not beside it")
    elif sensor == "tip-pose":
        if at is not None:
            raise ValueError(f"{_WHERE}: sensor_at is for sensor='shape' (the tip-pose sensor measures the tip)")
        sensor = TipPoseSensor(True if orientation is None else bool(orientation))
    elif sensor == "shape":
        at = robot.disc_positions() if at is None else tuple(at)
        sensor = ShapeSensor(tuple(float(s) for s in at), False if orientation is None else bool(orientation))
    else:
        raise ValueError(f"{_WHERE}: sensor must be one of ('tip-pose', 'shape') (or a sensor object such as "
                         f"cf.spatial.ShapeSensor(at)), got {sensor!r}")
    for s in sensor.sample_at() or ():
        robot._check_position("sensor_at", s)
    return sensor


def _pose_value(p, R):
    with standard_promotion():
        return jnp.concatenate([p, jaxlie.SO3.from_matrix(R).wxyz])
