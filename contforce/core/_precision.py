"""Floating-point precision: contforce runs in float64 unless told otherwise.

The compliance matrix of a thin rod is ill-conditioned (its singular values differ
by a factor of about 275 for the paper's robot), and the force estimate is obtained
by inverting it, so float32 loses most of the digits that matter. contforce
therefore turns on JAX's 64-bit mode when it is imported, as jaxsim does.

To opt out (for example to run float32 on an accelerator), set the environment
variable ``CONTFORCE_ENABLE_X64=0`` before importing contforce. Everything still
runs; tolerances are then those of float32 and the solver's defaults should be
loosened accordingly.
"""

import os

import jax


def _x64_requested() -> bool:
    value = os.environ.get("CONTFORCE_ENABLE_X64", "1").strip().lower()
    if value in ("1", "true", "yes", "on", ""):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    raise ValueError(
        f"CONTFORCE_ENABLE_X64 must be 0 or 1 (or true/false), got {value!r}"
    )


X64: bool = _x64_requested()
if X64:
    jax.config.update("jax_enable_x64", True)


def standard_promotion():
    """A context (or decorator) in which JAX promotes dtypes the standard way.

    contforce's own arithmetic promotes nothing implicitly (its tests run under
    `jax_numpy_dtype_promotion="strict"`); jaxlie's SO(3) and SE(3) maths mixes integer
    and float arrays internally, so every call into jaxlie runs inside this context.
    """
    return jax.numpy_dtype_promotion("standard")
