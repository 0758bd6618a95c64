"""The spatial tendon-driven continuum robot: a Cosserat rod with general tendon
routing (Rucker & Webster, IEEE T-RO 2011), behind the model interface."""

from ._rod import SpatialRodSolution as SpatialRodSolution, SpatialSolver as SpatialSolver, hat as hat, vee as vee
from ._robot import (
    SpatialTendonRobot as SpatialTendonRobot,
    default_tendons as default_tendons,
    two_segment_tendons as two_segment_tendons,
)
from ._scenarios import disc_load as disc_load, spatial_test1 as spatial_test1, spatial_test2 as spatial_test2
from ._tendons import (
    AbstractRouting as AbstractRouting,
    FunctionRouting as FunctionRouting,
    HelicalRouting as HelicalRouting,
    StraightRouting as StraightRouting,
    Tendon as Tendon,
)
