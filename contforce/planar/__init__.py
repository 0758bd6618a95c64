"""The planar tendon-driven continuum robot of Rucker & Webster (IROS 2011): an
elastica bent by tendons and a tip load, solved by shooting on u(0), with exact J
and C; the paper's two test scenarios."""

from ._robot import (
    PAPER_DIAMETER as PAPER_DIAMETER,
    PAPER_LENGTH as PAPER_LENGTH,
    PAPER_YOUNGS_MODULUS as PAPER_YOUNGS_MODULUS,
    PlanarTendonRobot as PlanarTendonRobot,
)
from ._rod import unloaded_tip_pose as unloaded_tip_pose
from ._scenarios import paper_test1 as paper_test1, paper_test2 as paper_test2
from ._solve import (
    RodSolution as RodSolution,
    jacobians as jacobians,
    solve_rod as solve_rod,
    stability as stability,
    tip_pose as tip_pose,
    tip_pose_and_jacobians as tip_pose_and_jacobians,
)
from ._solver import ShootingSolver as ShootingSolver
