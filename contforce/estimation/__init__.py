"""Estimation: the paper's EKF and principled force filters behind one interface,
one module per family (`_paper`, `_kalman`, `_window`; `_static` for a static load's
batch MAP, evidence and model comparison) on the shared pieces of
`_base`. Every filter runs on any `cf.AbstractForceModel`."""

from ._base import (
    AbstractForceFilter as AbstractForceFilter,
    FilterStep as FilterStep,
    chi2_threshold as chi2_threshold,
    run_filter as run_filter,
)
from ._kalman import (
    AbstractLineSearch as AbstractLineSearch,
    BacktrackingLineSearch as BacktrackingLineSearch,
    FullStep as FullStep,
    GaussianState as GaussianState,
    IteratedEKF as IteratedEKF,
    JumpStatistics as JumpStatistics,
    JumpTest as JumpTest,
    RecursiveEKF as RecursiveEKF,
    UnscentedKF as UnscentedKF,
)
from ._paper import PaperEKF as PaperEKF, paper_ekf_step as paper_ekf_step, paper_ekf_update as paper_ekf_update
from ._static import (
    ModelComparison as ModelComparison,
    StaticLoadEstimate as StaticLoadEstimate,
    compare_models as compare_models,
    static_load_map as static_load_map,
)
from ._adaptive import AdaptiveWindowMAP as AdaptiveWindowMAP
from ._window import (
    AbstractWindowLinearization as AbstractWindowLinearization,
    ExactLinearization as ExactLinearization,
    StoredLinearization as StoredLinearization,
    SlidingWindowMAP as SlidingWindowMAP,
    check_relinearize as check_relinearize,
)
