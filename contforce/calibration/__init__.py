"""Calibration: a model's uncertain parameters (stiffness, tendon routing, tension
scales, the sensor's frame, any array field) with Gaussian priors, fitted to static
data by regularised nonlinear least squares through the rod's solve, with their
Laplace covariance and an identifiability report; their uncertainty carried into
the estimates (`UncertainModel`, estimated with the load or considered)."""

from ._calibrate import Calibration as Calibration, calibrate as calibrate, kabsch as kabsch
from ._data import StaticData as StaticData
from ._model import SetupModel as SetupModel
from ._simulate import simulate_static as simulate_static
from ._parameters import (
    AbstractParameter as AbstractParameter,
    LoadTransmission as LoadTransmission,
    Offset as Offset,
    Scale as Scale,
    SensorFrame as SensorFrame,
    Setup as Setup,
    StiffnessScale as StiffnessScale,
    TendonAngle as TendonAngle,
    TendonOffset as TendonOffset,
    TensionScale as TensionScale,
    setup_at as setup_at,
)
from ._rig import FrictionLoss as FrictionLoss, GravityDirection as GravityDirection, Precurvature as Precurvature
from ._bounds import (
    ParameterBound as ParameterBound,
    ParameterLinearization as ParameterLinearization,
    force_crlb as force_crlb,
    linearize_parameters as linearize_parameters,
)
from ._uncertain import (
    AbstractTreatment as AbstractTreatment,
    ConsiderParameters as ConsiderParameters,
    EstimateParameters as EstimateParameters,
    UncertainModel as UncertainModel,
)
