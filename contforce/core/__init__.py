"""The leaf of contforce: results and checks, covariance algebra, the model
interface and its spaces, the linear model and the scenario type. It imports nothing
else of contforce; every other package builds on it."""

from . import _precision as _precision  # noqa: F401  (x64 first)
from ._precision import standard_promotion as standard_promotion
from ._checks import (
    check_covariance as check_covariance,
    check_vector as check_vector,
    concrete as concrete,
    is_concrete as is_concrete,
)
from ._linalg import psd_solve as psd_solve, symmetrize as symmetrize
from ._linear import LinearForceModel as LinearForceModel
from ._model import (
    AbstractForceModel as AbstractForceModel,
    Linearization as Linearization,
    Prediction as Prediction,
    check_model as check_model,
)
from ._realtime import (
    backend_started as backend_started,
    configure_realtime_cpu as configure_realtime_cpu,
    with_hoisted_loops as with_hoisted_loops,
)
from ._results import (
    RESULTS as RESULTS,
    first_failure as first_failure,
    raise_if_failed as raise_if_failed,
    with_finite_check as with_finite_check,
)
from ._scenario import Scenario as Scenario
from ._spaces import (
    SO2 as SO2,
    SO3 as SO3,
    AbstractSpace as AbstractSpace,
    Euclidean as Euclidean,
    ProductSpace as ProductSpace,
)
