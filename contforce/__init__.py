"""contforce: probabilistic, deflection-based force sensing for continuum robots.

The library: `core` (results, checks, the model interface), `numerics` (fixed-step
integration, the shooting core), the robot models `planar` and `spatial`,
`estimation`, `analysis`, `simulation`, `calibration`, and `plot` (matplotlib, imported on
demand). The command line and its configs live in `contforce.apps`, above the
library; `import contforce` loads neither `apps` nor matplotlib.

Importing contforce turns on JAX's float64 mode (the compliance matrix is
ill-conditioned); set ``CONTFORCE_ENABLE_X64=0`` before import to opt out.
"""

from .core import (  # the core first: it turns on x64
    RESULTS as RESULTS,
    SO2 as SO2,
    SO3 as SO3,
    AbstractForceModel as AbstractForceModel,
    AbstractSpace as AbstractSpace,
    Euclidean as Euclidean,
    LinearForceModel as LinearForceModel,
    Linearization as Linearization,
    Prediction as Prediction,
    ProductSpace as ProductSpace,
    Scenario as Scenario,
    configure_realtime_cpu as configure_realtime_cpu,
)
from .numerics import (
    ConjugatePointTest as ConjugatePointTest,
    Stability as Stability,
    FixedStepAdjoint as FixedStepAdjoint,
    LoopedRungeKutta as LoopedRungeKutta,
    UnrolledRungeKutta as UnrolledRungeKutta,
)
from . import planar as planar
from .planar import (
    PlanarTendonRobot as PlanarTendonRobot,
    RodSolution as RodSolution,
    ShootingSolver as ShootingSolver,
    jacobians as jacobians,
    paper_test1 as paper_test1,
    paper_test2 as paper_test2,
    solve_rod as solve_rod,
    tip_pose as tip_pose,
    tip_pose_and_jacobians as tip_pose_and_jacobians,
    unloaded_tip_pose as unloaded_tip_pose,
)
from . import spatial as spatial
from .spatial import (
    SpatialRodSolution as SpatialRodSolution,
    SpatialSolver as SpatialSolver,
    SpatialTendonRobot as SpatialTendonRobot,
    Tendon as Tendon,
    disc_load as disc_load,
    spatial_test1 as spatial_test1,
    spatial_test2 as spatial_test2,
)

from . import calibration as calibration
from .analysis import (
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
    sensor_names as sensor_names,
    workspace_grid as workspace_grid,
    worst_force_sigma as worst_force_sigma,
    ellipse as ellipse,
    force_crlb as force_crlb,
    force_information as force_information,
    rms as rms,
    scenario_force_crlb as scenario_force_crlb,
    trajectory_force_crlb as trajectory_force_crlb,
    pose_from_actuation_uncertainty as pose_from_actuation_uncertainty,
    pose_from_force_uncertainty as pose_from_force_uncertainty,
)
from .estimation import (
    AbstractForceFilter as AbstractForceFilter,
    AbstractLineSearch as AbstractLineSearch,
    AbstractWindowLinearization as AbstractWindowLinearization,
    BacktrackingLineSearch as BacktrackingLineSearch,
    ExactLinearization as ExactLinearization,
    FullStep as FullStep,
    JumpTest as JumpTest,
    chi2_threshold as chi2_threshold,
    StoredLinearization as StoredLinearization,
    FilterStep as FilterStep,
    GaussianState as GaussianState,
    IteratedEKF as IteratedEKF,
    PaperEKF as PaperEKF,
    RecursiveEKF as RecursiveEKF,
    SlidingWindowMAP as SlidingWindowMAP,
    AdaptiveWindowMAP as AdaptiveWindowMAP,
    UnscentedKF as UnscentedKF,
    ModelComparison as ModelComparison,
    StaticLoadEstimate as StaticLoadEstimate,
    compare_models as compare_models,
    static_load_map as static_load_map,
    paper_ekf_step as paper_ekf_step,
    paper_ekf_update as paper_ekf_update,
    run_filter as run_filter,
)
from .simulation import (
    ErrorStatistics as ErrorStatistics,
    MonteCarloResult as MonteCarloResult,
    run_trials as run_trials,
    summarize as summarize,
    trial_measurements as trial_measurements,
    SelectionResult as SelectionResult,
    selection_monte_carlo as selection_monte_carlo,
    monte_carlo as monte_carlo,
    monte_carlo_rmse as monte_carlo_rmse,
    scenario_from_spec as scenario_from_spec,
    simulate_measurements as simulate_measurements,
    true_measurements as true_measurements,
)

__version__ = "0.1.0"
