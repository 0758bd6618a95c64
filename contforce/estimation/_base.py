r"""The filter interface and the pieces every filter is built from.

A filter is an `eqx.Module` with `init(model, z0) -> state` and
`step(model, state, z) -> (state, FilterStep)`; `run_filter` scans it over a
measurement sequence. `model` is any `cf.AbstractForceModel` (the planar robot,
`cf.LinearForceModel`, …): a filter reads the actuator count, the load's dimension,
the measurement's layout and its residual from the model, never from a literal.

Measurements are $z = [g(\tau, F) \oplus v_p;\ \tau + v_\tau]$, $v \sim N(0, Q)$,
with $Q$ (in the measurement's tangent space) the covariance the filter is told
(Q/N for an N-average sensor). The state of the recursive filters is $x = [\tau, F]$.

The shared pieces, as in dynamax: `linearized_measurement` (h, H and the solve's
result at x), `joseph_update` (the Kalman update in Joseph form),
`information_inverse`, `mahalanobis`, `load_prior`.
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..core import psd_solve, symmetrize
from ..core import RESULTS, with_finite_check


class FilterStep(eqx.Module):
    """What a filter reports at each step: the load mean (d,) and covariance (d, d) in
    SI units, and the `result` of the model solves and update behind this step (a
    `cf.RESULTS`: a failed step is counted, never propagated: the filter keeps its
    previous state, or, where the model has no solution at its state, restarts from
    its prior; `ok` is `result == RESULTS.successful`)."""

    F_mean: Float[Array, " d"]
    F_cov: Float[Array, "d d"]
    result: RESULTS

    @property
    def ok(self):
        """Whether the step succeeded (a boolean array, batched like the step)."""
        return self.result == RESULTS.successful


class AbstractForceFilter(eqx.Module):
    """A force filter: a strategy passed to `run_filter` and `monte_carlo`."""

    @abc.abstractmethod
    def init(self, model, z0: Array):
        """The initial state, given the model and the first measurement (for sizes)."""

    @abc.abstractmethod
    def step(self, model, state, z: Array):
        """Consume one measurement; return `(new_state, FilterStep)`."""


@eqx.filter_jit
def run_filter(filt: AbstractForceFilter, model, zs: Float[Array, "T m"]) -> FilterStep:
    """Run a filter over measurements `zs` (T, m) with `lax.scan`; returns the
    `FilterStep` of every step, stacked along a leading time axis. Compiled once per
    filter type, model structure and shape of `zs` (`equinox.filter_jit`): another
    filter covariance, robot parameter or measurement reuses the program."""
    state = filt.init(model, zs[0])

    def body(state, z):
        return filt.step(model, state, z)

    _, steps = jax.lax.scan(body, state, zs)
    return steps


def mask(ok, new, old):
    """`new` where `ok`, else `old`, leaf by leaf."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old)


def report(result, mean, cov) -> FilterStep:
    """The `FilterStep` of a step whose solves and update ended with `result`: the
    result turns `nonfinite` if the mean or covariance is not finite, and a failed
    step reports a NaN covariance."""
    result = with_finite_check(result, mean, cov)
    ok = result == RESULTS.successful
    return FilterStep(mean, jnp.where(ok, cov, jnp.nan), result)


def as_matrix(value, d: int) -> Float[Array, "d d"]:
    """A covariance given as a (d, d) matrix or as one variance per axis (a scalar)."""
    value = jnp.asarray(value, dtype=float)
    return value * jnp.eye(d) if value.ndim == 0 else value


def as_vector(value, d: int) -> Float[Array, " d"]:
    """A (d,) vector, or a scalar broadcast to d components."""
    value = jnp.asarray(value, dtype=float)
    return jnp.full(d, value) if value.ndim == 0 else value


def linearized_measurement(model, x):
    """At the state x = [τ, F]: the predicted measurement h = [g(τ, F); τ], its tangent
    Jacobian H = [[J, C], [I, 0]] and the solve's result."""
    n = model.num_actuators
    lin = model.linearize(x[:n], x[n:])
    return model.measurement(lin.value, x[:n]), model.measurement_jacobian(lin.J, lin.C), lin.result


def joseph_update(x_prior, P_prior, H, residual, Q, updated=None):
    r"""The Kalman update with the Joseph-form covariance (valid for any gain):
    $S = HP^-H^\top + Q$, $K = P^-H^\top S^{-1}$, $x = x^- + K r$,
    $P = (I-KH)P^-(I-KH)^\top + KQK^\top$. With `updated` (k,) booleans, the rows
    of K for the other states are zeroed (the Schmidt–Kalman update of consider
    states: their mean and covariance kept, their cross-covariance updated).
    Returns `(x, P, S, K)`."""
    S = symmetrize(H @ P_prior @ H.T + Q)
    K = psd_solve(S, H @ P_prior).T
    if updated is not None:
        K = jnp.where(updated[:, None], K, 0.0)
    x = x_prior + K @ residual
    A = jnp.eye(P_prior.shape[0]) - K @ H
    P = symmetrize(A @ P_prior @ A.T + K @ Q @ K.T)
    return x, P, S, K


#: The log of the false-alarm rate of every χ² test a filter makes (the jump test, the
#: change-point test) unless its threshold is given: e⁻⁸ ≈ 3.4·10⁻⁴ per candidate.
LOG_FALSE_ALARM = -8.0


def chi2_threshold(d: int) -> float:
    r"""The value a $\chi^2_d$ variable exceeds with probability $e^{-8}$: the default
    threshold of a test on a d-dimensional load (16 for d = 2, exactly: the tail of
    $\chi^2_2$ is $e^{-x/2}$; 12.9, 18.6 and 25.0 for d = 1, 3 and 6)."""
    if d == 2:
        return -2.0 * LOG_FALSE_ALARM
    from scipy.special import gammainccinv  # deferred: scipy is not needed to import contforce

    return float(2.0 * gammainccinv(d / 2.0, math.exp(LOG_FALSE_ALARM)))


def information_inverse(A):
    """The inverse of a symmetric positive-definite matrix (any leading batch shape),
    by Cholesky."""
    if A.ndim > 2:
        return jax.vmap(information_inverse)(A)
    return symmetrize(psd_solve(A, jnp.eye(A.shape[-1], dtype=A.dtype)))


def mahalanobis(A, x):
    """xᵀA⁻¹x for a symmetric positive-definite A (any leading batch shape)."""
    if A.ndim > 2:
        return jax.vmap(mahalanobis)(A, x)
    return x @ psd_solve(A, x)


#: Added to a difference of covariances that may be singular (N²).
DIFF_JITTER = 1e-12
