"""Generic numerics of the rod models: fixed-step Runge--Kutta integration, the
shooting core with its implicit-function derivatives, and small SO(3) algebra."""

from ._fixed_step import FixedStepAdjoint as FixedStepAdjoint, fixed_step_solve as fixed_step_solve
from ._runge_kutta import (
    AbstractExplicitRungeKutta as AbstractExplicitRungeKutta,
    LoopedRungeKutta as LoopedRungeKutta,
    UnrolledRungeKutta as UnrolledRungeKutta,
)
from ._shooting import (
    ShootingParams as ShootingParams,
    ShootingProblem as ShootingProblem,
    Shot as Shot,
    all_zero as all_zero,
    call_with_throw as call_with_throw,
    instantiate_zeros as instantiate_zeros,
    mask_failed as mask_failed,
    shoot as shoot,
    shooting_result as shooting_result,
)
from ._stability import (
    ConjugatePointTest as ConjugatePointTest,
    Stability as Stability,
    conjugate_point_matrices as conjugate_point_matrices,
    determinants as determinants,
    is_stable as is_stable,
    unstable_where as unstable_where,
    without_gradient as without_gradient,
)
from ._so3 import (
    cross as cross,
    hat as hat,
    inv3 as inv3,
    mat_mat as mat_mat,
    mat_t_vec as mat_t_vec,
    mat_vec as mat_vec,
    vee as vee,
)
