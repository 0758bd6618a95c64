"""Measurement simulation, Monte Carlo, model selection, and scenarios from data."""

from ._montecarlo import (
    ErrorStatistics as ErrorStatistics,
    MonteCarloResult as MonteCarloResult,
    run_trials as run_trials,
    trial_measurements as trial_measurements,
    monte_carlo as monte_carlo,
    monte_carlo_rmse as monte_carlo_rmse,
    summarize as summarize,
)
from ._selection import SelectionResult as SelectionResult, selection_monte_carlo as selection_monte_carlo
from ._measurements import simulate_measurements as simulate_measurements, true_measurements as true_measurements
from ._scenarios import scenario_from_spec as scenario_from_spec, scenario_keys as scenario_keys
