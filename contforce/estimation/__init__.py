"""Estimation: the paper's EKF and principled force filters."""

from ._filters import (
    AbstractForceFilter as AbstractForceFilter,
    FilterStep as FilterStep,
    PaperEKF as PaperEKF,
    RecursiveEKF as RecursiveEKF,
    run_filter as run_filter,
)
from ._paper_ekf import paper_ekf_step as paper_ekf_step, paper_ekf_update as paper_ekf_update
