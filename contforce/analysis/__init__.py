"""Analysis: uncertainty propagation, ellipses and Cramér–Rao bounds."""

from ._bounds import (
    force_crlb as force_crlb,
    force_information as force_information,
    rms as rms,
    scenario_force_crlb as scenario_force_crlb,
    trajectory_force_crlb as trajectory_force_crlb,
)
from ._uncertainty import (
    ellipse as ellipse,
    pose_from_actuation_uncertainty as pose_from_actuation_uncertainty,
    pose_from_force_uncertainty as pose_from_force_uncertainty,
)
from ._sensors import (
    Allocation as Allocation,
    BoundMap as BoundMap,
    RequiredAccuracy as RequiredAccuracy,
    SensableDirections as SensableDirections,
    Sensitivities as Sensitivities,
    allocate_budget as allocate_budget,
    bound_map as bound_map,
    bound_sensitivities as bound_sensitivities,
    bound_sensitivities_from_jacobians as bound_sensitivities_from_jacobians,
    required_pose_scale_from_jacobians as required_pose_scale_from_jacobians,
    sensable_directions_from_jacobians as sensable_directions_from_jacobians,
    worst_force_sigma_from_jacobians as worst_force_sigma_from_jacobians,
    required_pose_scale as required_pose_scale,
    required_pose_scale_map as required_pose_scale_map,
    sensable_directions as sensable_directions,
    sensor_cost as sensor_cost,
    position_rows as position_rows,
    sensor_names as sensor_names,
    workspace_grid as workspace_grid,
    worst_force_sigma as worst_force_sigma,
)
