"""The spatial tendon-driven continuum robot: a Cosserat rod with general tendon
routing (Rucker & Webster, IEEE T-RO 2011), behind the model interface; the load
and sensor strategies of its force-sensing model; its test scenarios."""

from ..numerics import hat as hat, vee as vee
from ._loads import (
    AbstractLoad as AbstractLoad,
    CandidatePointForce as CandidatePointForce,
    DistributedForce as DistributedForce,
    ForceDensity as ForceDensity,
    KnownDirection as KnownDirection,
    PointForce as PointForce,
    TipForce as TipForce,
    TipWrench as TipWrench,
)
from ._robot import SpatialTendonRobot as SpatialTendonRobot
from ._scenarios import disc_load as disc_load, distributed_load as distributed_load, spatial_test1 as spatial_test1, spatial_test2 as spatial_test2
from ._sensors import AbstractSensor as AbstractSensor, ShapeSensor as ShapeSensor, TipPoseSensor as TipPoseSensor
from ._solve import SpatialRodSolution as SpatialRodSolution
from ._solver import SpatialSolver as SpatialSolver, approximate_slope as approximate_slope
from ._tendons import (
    DEFAULT_LENGTH as DEFAULT_LENGTH,
    AbstractRouting as AbstractRouting,
    FunctionRouting as FunctionRouting,
    HelicalRouting as HelicalRouting,
    StraightRouting as StraightRouting,
    Tendon as Tendon,
    default_tendons as default_tendons,
    two_segment_tendons as two_segment_tendons,
)
