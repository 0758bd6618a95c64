"""Checks of the spatial robot's inputs: a `ValueError` naming the argument, its unit
and what is wrong, before any work (traced values are not checked)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..core import concrete

WHERE = "SpatialTendonRobot"


def check_scalar(name, value, unit, *, positive=True, allow_zero=False):
    arr = concrete(value)
    if arr is None:
        return
    if arr.shape != ():
        raise ValueError(f"{WHERE}: {name} must be a scalar ({unit}), got shape {arr.shape}")
    if not np.isfinite(arr):
        raise ValueError(f"{WHERE}: {name} must be finite ({unit}), got {float(arr)!r}")
    if positive and (arr < 0 or (arr == 0 and not allow_zero)):
        need = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{WHERE}: {name} must be {need} ({unit}), got {float(arr)!r}")


def check_vector(name, value, unit):
    arr = concrete(value)
    if arr is None:
        return
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{WHERE}: {name} must be a finite 3-vector ({unit}), got {arr.tolist()}")


def stiffness(name, value, unit):
    K = jnp.asarray(value, dtype=float)
    if K.shape == (3,):
        K = jnp.diag(K)
    if K.shape != (3, 3):
        raise ValueError(f"{WHERE}: {name} must be a (3,) diagonal or a (3, 3) matrix ({unit}), got shape {K.shape}")
    arr = concrete(K)
    if arr is not None:
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{WHERE}: {name} must be finite ({unit})")
        if not np.allclose(arr, arr.T, rtol=1e-12, atol=0) or np.min(np.linalg.eigvalsh(arr)) <= 0:
            raise ValueError(f"{WHERE}: {name} must be symmetric positive definite ({unit}), got {arr.tolist()}")
    return K


def check_loads(robot, tensions, force, moment):
    dtype = jnp.result_type(float)
    tensions = jnp.asarray(tensions, dtype=dtype)
    n = robot.num_tendons
    if tensions.shape != (n,):
        raise ValueError(f"tensions must have shape ({n},) (one tension per tendon, N), got shape {tensions.shape}; "
                         "use jax.vmap for batches")
    arr = concrete(tensions)
    if arr is not None and (not np.all(np.isfinite(arr)) or np.any(arr < 0)):
        raise ValueError(f"tensions must be finite and non-negative (N), got {arr.tolist()}")
    out = []
    for name, x in (("force", force), ("moment", moment)):
        x = jnp.zeros(3, dtype) if x is None else jnp.asarray(x, dtype=dtype)
        if x.shape != (3,):
            raise ValueError(f"{name} must have shape (3,) (world frame), got shape {x.shape}; use jax.vmap for batches")
        arr = concrete(x)
        if arr is not None and not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr.tolist()}")
        out.append(x)
    return tensions, out[0], out[1]
