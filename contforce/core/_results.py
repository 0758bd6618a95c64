"""Status codes returned by contforce's solvers (never raised inside jit/vmap)."""

import os

import equinox as eqx
import equinox.internal as eqxi
import jax.numpy as jnp
import numpy as np


class RESULTS(eqxi.Enumeration):
    """The outcome of a solve. Each member's value is its own error message.

    Compare with `==` (works on traced and batched values), e.g.
    `sol.result == cf.RESULTS.successful`; `cf.RESULTS[sol.result]` gives the message
    of a concrete (non-batched) result ("successful" for a success).
    """

    successful = "successful"
    newton_max_steps_reached = (
        "contforce: the shooting solver's Newton iteration on u(0) did not converge "
        "within ShootingSolver.max_newton_steps. The load may be past a buckling "
        "point (a large compressive tip force), or the initial guess too far off: "
        "try a warm start (u0=...), a smaller load step, or more Newton steps."
    )
    newton_failed = (
        "contforce: the shooting solver's Newton iteration on u(0) failed (a singular "
        "or diverging step)."
    )
    nonfinite = (
        "contforce: a non-finite value appeared (a NaN or inf input, a diverging "
        "integration, or a filter update that lost positive definiteness); the result "
        "is not valid."
    )
    integration_failed = (
        "contforce: the fixed-step integration of the rod did not complete "
        "(diffrax reported a failure); the pose is not valid."
    )
    map_failed = (
        "contforce: the static-load MAP's Levenberg-Marquardt iteration did not converge "
        "within max_iterations (static_load_map); the estimate and evidence are not valid."
    )
    calibration_failed = (
        "contforce: the calibration's Levenberg-Marquardt iteration did not converge within "
        "max_steps (calibrate); the parameters and their covariance are not valid."
    )
    unstable = (
        "contforce: the equilibrium the shooting solver found is elastically unstable (a "
        "conjugate point on the rod, by the conjugate-point test of the solver's stability): "
        "the load is past a buckling load of this shape and the rod would snap to another; "
        "its pose is not returned. Try a warm start from a stable neighbour, or a smaller load."
    )


#: The failure members, in order of definition (`first_failure` picks the last present).
_FAILURES = (
    RESULTS.newton_max_steps_reached,
    RESULTS.newton_failed,
    RESULTS.nonfinite,
    RESULTS.integration_failed,
    RESULTS.map_failed,
    RESULTS.calibration_failed,
    RESULTS.unstable,
)


def first_failure(results: RESULTS, mask=None) -> RESULTS:
    """One result for a batch of them (any leading shape): `successful` if every
    entry (where `mask` is True) succeeded, else one of the failures (the one with
    the largest code, so the choice does not depend on the order)."""
    failed = results != RESULTS.successful
    if mask is not None:
        failed = failed & mask
    out = RESULTS.successful
    for member in _FAILURES:  # in order of definition: the last present wins
        out = RESULTS.where(jnp.any(failed & (results == member)), member, out)
    return out


def with_finite_check(result: RESULTS, *values) -> RESULTS:
    """`result`, or `RESULTS.nonfinite` where it is successful but a value is NaN or inf."""
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in values]))
    return RESULTS.where((result == RESULTS.successful) & ~finite, RESULTS.nonfinite, result)


def raise_if_failed(results: RESULTS) -> None:
    """Raise `equinox.EquinoxRuntimeError` with the message of a concrete result (any
    shape: one of its failures, as `first_failure` picks) unless it is successful.

    The eager form of `throw=True`: a solver called outside jit runs its `throw=False`
    program (one compiled program for both) and raises here, with the message and the
    error type that `throw=True` raises inside jit (and, like it, returns quietly under
    `EQX_ON_ERROR=nan`: the values are NaN already)."""
    if os.environ.get("EQX_ON_ERROR") == "nan":
        return
    failed = np.asarray(results != RESULTS.successful)
    if not np.any(failed):
        return
    for member in reversed(_FAILURES):  # the one first_failure picks
        if np.any(np.asarray(results == member)):
            raise eqx.EquinoxRuntimeError(RESULTS[member])
