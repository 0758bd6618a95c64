"""Estimation: the paper's EKF and principled force filters behind one interface."""

from ._filters import (
    AbstractForceFilter as AbstractForceFilter,
    FilterStep as FilterStep,
    GaussianState as GaussianState,
    IteratedEKF as IteratedEKF,
    PaperEKF as PaperEKF,
    RecursiveEKF as RecursiveEKF,
    SlidingWindowMAP as SlidingWindowMAP,
    AdaptiveWindowMAP as AdaptiveWindowMAP,
    UnscentedKF as UnscentedKF,
    run_filter as run_filter,
)
from ._paper_ekf import paper_ekf_step as paper_ekf_step, paper_ekf_update as paper_ekf_update
