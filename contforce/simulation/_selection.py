r"""Monte Carlo of Bayesian model selection: how often the evidence picks the right
candidate (which disc a weight hangs from), beside what the information predicts.

Each candidate k in turn is the truth: its noise-free measurements of the scenario
plus noise, trial i's drawn from `fold_in(PRNGKey(seed), k · num_trials + i)` (so the
numbers do not depend on the batch size), go to `cf.compare_models` over all the
candidates. The prediction: for the truth k and a rival j, let $\delta_{kj}$ be the
least χ² with which j fits k's noise-free measurements (j's static-load MAP on them).
To first order the log Bayes factor of k over j is then $N(\delta_{kj}/2,
\delta_{kj})$, so j wins with probability $\Phi(-\sqrt{\delta_{kj}}/2)$, and the truth
is picked with probability at least $1 - \sum_{j \ne k} \Phi(-\sqrt{\delta_{kj}}/2)$
(`predicted_accuracy`, a union bound).
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..core import check_covariance
from ..core import check_model
from ..estimation import compare_models
from ._measurements import true_measurements
from ._montecarlo import trial_measurements
from ..core import Scenario


class SelectionResult(eqx.Module):
    """The outcome of `selection_monte_carlo` (NumPy arrays).

    - `confusion` (K, K): trials with candidate k true (row) in which candidate j was
      picked (column); `accuracy` (K,): its diagonal over the trials.
    - `truth_posterior` (K, N): the true candidate's posterior in each trial.
    - `failures` (K,): trials in which the true candidate's MAP failed or did not converge.
    - `separation` (K, K): δ_kj, the least χ² of candidate j on k's noise-free
      measurements (0 on the diagonal); `predicted_accuracy` (K,): the union bound
      1 − Σ_j Φ(−√δ_kj / 2).
    - `F_est` (K, N, d): the true candidate's load estimate in each trial.
    """

    confusion: np.ndarray
    accuracy: np.ndarray
    truth_posterior: np.ndarray
    failures: np.ndarray
    separation: np.ndarray
    predicted_accuracy: np.ndarray
    F_est: np.ndarray


@eqx.filter_jit
def _truth_of(model, scenario):
    return true_measurements(model, scenario)


@eqx.filter_jit
def _batch(candidates, z_true, indices, noise, Q_sensor, Q_filter, num_average, seed, space, map_options):
    """The trials `indices` (`noise` 1), or the noise-free measurements (`noise` 0):
    one compiled program for both, and for every call with the same candidates'
    structure and shapes."""

    def one(i):
        zs = z_true + noise * (trial_measurements(z_true, Q_sensor, num_average, seed, i, space) - z_true)
        c = compare_models(candidates, zs, Q_filter, **map_options)
        return c.posterior, c.estimates.F, c.estimates.ok, c.estimates.chi2

    return jax.vmap(one)(indices)


def selection_monte_carlo(
    candidates: Sequence,
    scenario: Scenario,
    Q_sensor,
    *,
    num_trials: int,
    num_average: int = 1,
    seed: int = 0,
    batch_size: int = 64,
    truths: Sequence[int] | None = None,
    **map_options,
) -> SelectionResult:
    """Monte Carlo of `cf.compare_models` over `candidates` (see the module docstring):
    each candidate (or those of `truths`) is the truth of `num_trials` trials of the
    `scenario` (a static load: every step's measurement, the mean of `num_average`
    draws of N(0, Q_sensor), goes into one static-load MAP per candidate).
    `map_options` go to `cf.static_load_map`."""
    candidates = list(candidates)
    if not candidates:
        raise ValueError("selection_monte_carlo: give at least one candidate")
    for k, m in enumerate(candidates):
        check_model(m, f"selection_monte_carlo: candidates[{k}]")
    check_covariance("selection_monte_carlo: Q_sensor", Q_sensor, candidates[0].measurement_space.dim)
    if int(num_trials) < 1 or int(num_average) < 1 or int(batch_size) < 1:
        raise ValueError("selection_monte_carlo: num_trials, num_average and batch_size must be >= 1")
    K = len(candidates)
    truths = list(range(K)) if truths is None else [int(k) for k in truths]
    Q_sensor = jnp.asarray(Q_sensor, dtype=float)
    Q_filter = Q_sensor / num_average
    space = candidates[0].measurement_space

    run = lambda z_true, indices, noise: _batch(candidates, z_true, indices, noise, Q_sensor, Q_filter, num_average,
                                                jnp.asarray(seed, dtype=jnp.uint32), space, map_options)
    N, B = int(num_trials), min(int(batch_size), int(num_trials))
    confusion = np.zeros((K, K), dtype=int)
    truth_posterior = np.zeros((K, N))
    failures = np.zeros(K, dtype=int)
    separation = np.full((K, K), np.nan)
    F_est = np.full((K, N, candidates[0].load_dim), np.nan)
    for k in truths:
        z_true, ok = _truth_of(candidates[k], scenario)
        if not bool(np.all(ok)):
            raise ValueError(f"selection_monte_carlo: the model solve of candidate {k}'s truth failed")
        delta = np.asarray(run(z_true, jnp.zeros(B, dtype=int), jnp.asarray(0.0))[3][0])
        separation[k] = np.where(np.arange(K) == k, 0.0, delta)
        for start in range(0, N, B):
            idx = k * N + start + np.arange(B)  # the last batch padded, its extra trials dropped
            post, F, ok, _ = (np.asarray(a) for a in run(z_true, jnp.asarray(idx), jnp.asarray(1.0)))
            keep = slice(0, min(B, N - start))
            post, F, ok = post[keep], F[keep], ok[keep]
            picked = np.argmax(post, axis=1)
            np.add.at(confusion[k], picked, 1)
            truth_posterior[k, start:start + len(picked)] = post[:, k]
            failures[k] += int(np.sum(~ok[:, k]))
            F_est[k, start:start + len(picked)] = F[:, k]
    from scipy.stats import norm  # here, not at import (slow to import)

    with np.errstate(invalid="ignore"):
        accuracy = np.where(np.isin(np.arange(K), truths), np.diag(confusion) / N, np.nan)
        rivals = np.where(np.eye(K, dtype=bool), 0.0, norm.cdf(-np.sqrt(separation) / 2))
        predicted = np.clip(1.0 - np.sum(rivals, axis=1), 0.0, 1.0)
    return SelectionResult(confusion, accuracy, truth_posterior, failures, separation, predicted, F_est)
