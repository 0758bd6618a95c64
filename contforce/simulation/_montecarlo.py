r"""Vmapped Monte Carlo of a force filter over a scenario.

Trial i's noise is drawn from `jax.random.fold_in(jax.random.PRNGKey(seed), i)`, so it
depends only on (seed, i), never on the batch size. Trials are `jax.vmap`-ed, time is
a `lax.scan`; the batches are a Python loop, so memory stays bounded.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..core import check_covariance
from ..core import check_model
from ..estimation import AbstractForceFilter, run_filter
from ._measurements import simulate_measurements, true_measurements
from ..core import Scenario

#: The probability mass inside a Gaussian's 1σ and 3σ intervals: the coverage of the
#: 1σ / 3σ ellipsoids (χ²_d quantiles) in any load dimension d.
P_1SIGMA, P_3SIGMA = 0.682689492, 0.997300204


class MonteCarloResult(eqx.Module):
    """Per-trial, per-step results (NumPy arrays, SI units) and summary metrics.

    - `F_est` (N, T, d), `F_cov` (N, T, d, d), `F_true` (T, d), `error` (N, T, d),
      `ok` (N, T) whether each step's solve succeeded.
    - `metrics`: a dict of summary numbers (see `summarize`).
    """

    F_est: np.ndarray
    F_cov: np.ndarray
    F_true: np.ndarray
    error: np.ndarray
    ok: np.ndarray
    metrics: dict


def run_trials(filt, model, z_true, Q_sensor, num_average, seed, indices):
    """The Monte Carlo trial function, shared by `monte_carlo`, `contforce sweep` and
    the figures: trial i (for each i of `indices`) filters `z_true` ⊕ noise drawn
    from `fold_in(PRNGKey(seed), i)` (the mean of `num_average` draws of
    N(0, Q_sensor), in the model's measurement space). Returns the stacked `FilterStep`s, shape (len(indices), T, ...).
    Compiled once per process for each filter type, model and shape: the covariances,
    `num_average` and `seed` are traced values, so another seed or sensor does not
    recompile; the indices may be sharded over devices."""
    return _run_trials(filt, model, z_true, jnp.asarray(Q_sensor, dtype=float),
                       jnp.asarray(num_average, dtype=float), jnp.asarray(seed), indices)


@eqx.filter_jit
def _run_trials(filt, model, z_true, Q_sensor, num_average, seed, indices):
    space = model.measurement_space

    def one(i):
        return run_filter(filt, model, trial_measurements(z_true, Q_sensor, num_average, seed, i, space))

    return jax.vmap(one)(indices)


def trial_measurements(z_true, Q_sensor, num_average, seed, i, space=None):
    """The measurements of Monte Carlo trial `i` (what `run_trials` filters): noise
    from `fold_in(PRNGKey(seed), i)`, in `space` (a model's `measurement_space`)."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), i)
    return simulate_measurements(key, z_true, Q_sensor, num_average, space)


def monte_carlo(
    robot,
    scenario: Scenario,
    filt: AbstractForceFilter,
    Q_sensor,
    *,
    num_trials: int,
    seed: int = 0,
    num_average: int = 1,
    batch_size: int = 256,
    device_batch: int | None = None,
    converge_threshold: float = 5e-3,
    truth=None,
) -> MonteCarloResult:
    """Run `num_trials` trials of `filt` on noisy measurements of `scenario`.

    **Arguments:** `robot` any model (`cf.AbstractForceModel`), the one the filter
    runs on; `truth` the model that simulates the measurements (default `robot`; a
    mismatch study gives the true rig here and the filter's belief as `robot`: they
    share the measurement space, and where the filter's load is longer than the
    scenario's, as a `cf.calibration.UncertainModel`'s [F; δu], the scenario's d
    components are the ones reported); `Q_sensor` the covariance of one raw measurement; each step's
    measurement is the mean of `num_average` raw ones (tell the filter
    `Q_sensor/num_average`); `seed`; `batch_size` trials brought back to the host at a
    time (bounds memory). `device_batch`: trials per compiled call, the last call
    padded; trial i's numbers then depend only on (seed, i) and `device_batch`, bitwise,
    whatever `batch_size` and `num_trials`. With the default None a call takes the
    smallest power of two of trials, at least 8, that holds a batch (at most
    `batch_size`), the last call padded: the calls of any `num_trials` up to a width
    reuse its compiled program, and trial i's noise depends only on (seed, i) (XLA may
    round the last bit differently at another width). Wider calls are faster on a CPU.
    `converge_threshold` (N) for the time-to-converge metric.
    """
    if num_trials < 1 or batch_size < 1 or num_average < 1 or (device_batch is not None and device_batch < 1):
        raise ValueError("num_trials, batch_size, device_batch and num_average must be positive integers")
    check_model(robot, "robot")
    truth = robot if truth is None else truth
    check_model(truth, "truth")
    if truth.measurement_space.dim != robot.measurement_space.dim or truth.num_actuators != robot.num_actuators:
        raise ValueError("truth and robot must measure the same things (measurement spaces of tangent dimension "
                         f"{truth.measurement_space.dim} and {robot.measurement_space.dim})")
    d = np.shape(scenario.F)[-1]
    if robot.load_dim < d:
        raise ValueError(f"the filter's model estimates {robot.load_dim} load components, the scenario has {d}")
    check_covariance("Q_sensor", Q_sensor, robot.measurement_space.dim)
    z_true, ok_true = true_measurements(truth, scenario)
    if not bool(jnp.all(ok_true)):
        bad = int(np.argmin(np.asarray(ok_true)))
        raise ValueError(f"scenario {scenario.name!r}: the model does not solve at step {bad}")
    Q_sensor = jnp.asarray(Q_sensor, dtype=float)
    parts = []
    average = jnp.asarray(num_average, dtype=float)
    for start in range(0, num_trials, batch_size):
        stop = min(start + batch_size, num_trials)
        width = _call_width(stop - start, batch_size) if device_batch is None else device_batch
        calls = [run_trials(filt, robot, z_true, Q_sensor, average, seed, jnp.arange(s, s + width))
                 for s in range(start, stop, width)]  # dispatched asynchronously
        calls = [(out.F_mean[..., :d], out.F_cov[..., :d, :d], out.ok) for out in calls]  # at the call's width
        for s, out in zip(range(start, stop, width), jax.device_get(calls)):
            parts.append([a[: min(width, stop - s)] for a in out])
    F_est, F_cov, ok = (np.concatenate(p) for p in zip(*parts))
    F_true = np.asarray(scenario.F)
    error = F_est - F_true[None]
    return MonteCarloResult(F_est, F_cov, F_true, error, ok, summarize(error, F_cov, ok, converge_threshold))


def _call_width(trials: int, batch_size: int) -> int:
    """The trials per compiled call for a batch of `trials`: the smallest power of two
    of at least 8 that holds them, capped at `batch_size` (a few widths, each compiled
    once, serve every batch)."""
    width = 8
    while width < trials:
        width *= 2
    return min(width, max(batch_size, trials))


class ErrorStatistics:
    """The Monte Carlo metrics, accumulated over blocks of trials (so that a sweep's
    stored results reduce in bounded memory, in fixed blocks). The one implementation
    behind `summarize`, `monte_carlo`'s metrics and `contforce sweep`'s summary.

    `add(error, F_cov, ok)` takes a block's force errors (N, T, d), reported
    covariances (N, T, d, d) and per-step success flags (N, T); failed steps are
    masked out of every statistic and counted. `metrics()` returns the dict that
    `summarize` documents."""

    def __init__(self, converge_threshold: float = 5e-3):
        self.converge_threshold = float(converge_threshold)
        self._sums = None
        self._ttc = []
        self._dim = None

    def add(self, error, F_cov, ok) -> None:
        error, F_cov, ok = np.asarray(error), np.asarray(F_cov), np.asarray(ok, dtype=bool)
        sq = np.sum(error**2, axis=-1)
        safe_cov = np.where(ok[..., None, None], F_cov, np.eye(F_cov.shape[-1]))
        m2 = np.einsum("ntI,ntIJ,ntJ->nt", error, np.linalg.inv(safe_cov), error)
        from scipy.stats import chi2  # here, not at import: scipy.stats takes most of a second to import

        d = self._dim = error.shape[-1]
        in1, in3 = chi2.ppf([P_1SIGMA, P_3SIGMA], d)
        sums = np.stack([
            np.where(ok, sq, 0.0).sum(axis=0),
            np.where(ok, m2, 0.0).sum(axis=0),
            (ok & (m2 <= in1)).sum(axis=0),
            (ok & (m2 <= in3)).sum(axis=0),
            ok.sum(axis=0),
        ])
        self._sums = sums if self._sums is None else self._sums + sums
        # the first step after which the error stays below the threshold (-1: never)
        small = ok & (np.sqrt(sq) < self.converge_threshold)
        tail = np.flip(np.cumprod(np.flip(small, axis=1), axis=1), axis=1).astype(bool)
        self._ttc.append(np.where(tail.any(axis=1), np.argmax(tail, axis=1), -1))

    def metrics(self) -> dict:
        from scipy.stats import chi2

        sq, m2, in1, in3, count = self._sums
        ttc = np.concatenate(self._ttc)
        N, T = ttc.size, count.size
        cnt = np.maximum(count, 1)
        rmse = np.sqrt(sq / cnt)
        nees = m2 / cnt
        lo, hi = chi2.ppf([0.025, 0.975], self._dim * N) / N
        converged = ttc[ttc >= 0]
        return dict(
            rmse=rmse,
            final_rmse=float(rmse[-1]),
            mean_rmse=float(np.mean(rmse)),
            nees=nees,
            final_nees=float(nees[-1]),
            nees_bounds=(float(lo), float(hi)),
            fraction_steps_nees_in_bounds=float(np.mean((nees >= lo) & (nees <= hi))),
            coverage_1sigma=in1 / cnt,
            coverage_3sigma=in3 / cnt,
            final_coverage_1sigma=float(in1[-1] / cnt[-1]),
            final_coverage_3sigma=float(in3[-1] / cnt[-1]),
            time_to_converge=ttc,
            median_time_to_converge=float(np.median(converged)) if converged.size else float("nan"),
            fraction_converged=float(converged.size / N),
            solver_failures=int(N * T - count.sum()),
        )


def summarize(error, F_cov, ok, converge_threshold=5e-3) -> dict:
    """Metrics over trials (failed steps masked out and counted):

    - `rmse` (T,) force RMSE per step (N), `final_rmse` at t = T−1, `mean_rmse` over
      the steps;
    - `nees` (T,) mean normalised estimation error squared eᵀP⁻¹e, `nees_bounds` the
      two-sided 95% χ² bounds of a mean of N trials (d dof each), and
      `fraction_steps_nees_in_bounds`;
    - `coverage_1sigma`, `coverage_3sigma` (T,): the fraction of trials whose true
      force lies inside the reported 1σ / 3σ ellipse (and their final values);
    - `time_to_converge`: per-trial first step after which |e| stays below the
      threshold, failed steps counting as not converged (−1 if never);
      `median_time_to_converge`, `fraction_converged`;
    - `solver_failures`: the number of failed steps.
    """
    stats = ErrorStatistics(converge_threshold)
    stats.add(error, F_cov, ok)
    return stats.metrics()


def monte_carlo_rmse(robot, scenario: Scenario, make_filter, sigmas, *, num_trials: int, seed: int = 0,
                     num_average=1, final_steps: int = 1):
    r"""The force RMSE (N) of a filter over `num_trials` trials, as a differentiable
    function of the sensor σ's (one per tangent component of the measurement, SI):
    trial i's noise is `sigmas/√num_average`
    times standard normals drawn from `fold_in(PRNGKey(seed), i)` (common random
    numbers: the same draws for every σ), and `make_filter(Q)` builds the filter,
    told $Q = \mathrm{diag}(\sigma^2)/N$. The RMSE is over the last `final_steps`
    steps. Differentiate it with `jax.jacfwd` (the filters' default solver supports
    forward mode): which sensor improvement lowers a real filter's error most."""
    sig = jnp.asarray(sigmas, dtype=float)
    z_true, _ = true_measurements(robot, scenario)
    T, m = z_true.shape[0], sig.shape[0]
    space = robot.measurement_space
    base = jax.random.PRNGKey(seed)
    normals = jax.vmap(lambda i: jax.random.normal(jax.random.fold_in(base, i), (T, m)))(jnp.arange(num_trials))
    scale = sig / jnp.sqrt(num_average)
    filt = make_filter(jnp.diag(scale**2))
    F_true = scenario.F

    def one(n):
        steps = run_filter(filt, robot, jax.vmap(space.retract)(z_true, n * scale[None]))
        return jnp.sum((steps.F_mean[-final_steps:] - F_true[-final_steps:]) ** 2, axis=-1)

    return jnp.sqrt(jnp.mean(jax.vmap(one)(normals)))
