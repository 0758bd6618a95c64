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
