"""Mechanics: the robot model, its shooting solver, and exact J and C."""

from ._integrator import FixedStepAdjoint as FixedStepAdjoint, UnrolledRungeKutta as UnrolledRungeKutta
from ._linear import LinearForceModel as LinearForceModel
from ._robot import PlanarTendonRobot as PlanarTendonRobot
from ._shooting import (
    RodSolution as RodSolution,
    ShootingSolver as ShootingSolver,
    jacobians as jacobians,
    solve_rod as solve_rod,
    tip_pose as tip_pose,
    tip_pose_and_jacobians as tip_pose_and_jacobians,
    unloaded_tip_pose as unloaded_tip_pose,
)
