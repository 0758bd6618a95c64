"""Analysis: uncertainty propagation and ellipses."""

from ._uncertainty import (
    ellipse as ellipse,
    pose_from_actuation_uncertainty as pose_from_actuation_uncertainty,
    pose_from_force_uncertainty as pose_from_force_uncertainty,
)
