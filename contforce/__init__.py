"""contforce: probabilistic, deflection-based force sensing for continuum robots.

Importing contforce turns on JAX's float64 mode (the compliance matrix is
ill-conditioned); set ``CONTFORCE_ENABLE_X64=0`` before import to opt out.
"""

from . import _precision as _precision  # noqa: F401  (enables x64 first)
from ._results import RESULTS as RESULTS
from .mechanics import (
    PlanarTendonRobot as PlanarTendonRobot,
    RodSolution as RodSolution,
    ShootingSolver as ShootingSolver,
    UnrolledRungeKutta as UnrolledRungeKutta,
    jacobians as jacobians,
    solve_rod as solve_rod,
    tip_pose as tip_pose,
    tip_pose_and_jacobians as tip_pose_and_jacobians,
    unloaded_tip_pose as unloaded_tip_pose,
)

__version__ = "0.1.0"
