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


def cross_section(radius, outer_radius, inner_radius, default_radius):
    """`(outer radius, inner radius, area, second moment of area)` of a solid rod
    (`radius`) or a tube (`outer_radius`, `inner_radius`), checked (m, m², m⁴)."""
    if radius is not None and (outer_radius is not None or inner_radius is not None):
        raise ValueError(f"{WHERE}: give either radius (a solid rod) or outer_radius and inner_radius (a tube)")
    if outer_radius is None:
        outer_radius = default_radius if radius is None else radius
    inner_radius = 0.0 if inner_radius is None else inner_radius
    check_scalar("outer_radius" if radius is None else "radius", outer_radius, "m")
    check_scalar("inner_radius", inner_radius, "m", allow_zero=True)
    ro, ri = concrete(outer_radius), concrete(inner_radius)
    if ro is not None and ri is not None and ri >= ro:
        raise ValueError(f"{WHERE}: inner_radius ({float(ri)}) must be smaller than outer_radius ({float(ro)}) m")
    ro, ri = jnp.asarray(outer_radius, dtype=float), jnp.asarray(inner_radius, dtype=float)
    return ro, ri, jnp.pi * (ro**2 - ri**2), jnp.pi * (ro**4 - ri**4) / 4


def material(youngs_modulus, shear_modulus, poisson_ratio, default_poisson_ratio):
    """`(E, G)` (Pa, either None when not given), checked; G from ν when not given."""
    E = None
    if youngs_modulus is not None:
        check_scalar("youngs_modulus", youngs_modulus, "Pa")
        E = jnp.asarray(youngs_modulus, dtype=float)
    if shear_modulus is not None and poisson_ratio is not None:
        raise ValueError(f"{WHERE}: give shear_modulus or poisson_ratio, not both")
    if shear_modulus is not None:
        check_scalar("shear_modulus", shear_modulus, "Pa")
        return E, jnp.asarray(shear_modulus, dtype=float)
    if E is None:
        return None, None
    nu = default_poisson_ratio if poisson_ratio is None else poisson_ratio
    check_scalar("poisson_ratio", nu, "1")
    nu_c = concrete(nu)
    if nu_c is not None and nu_c >= 0.5:
        raise ValueError(f"{WHERE}: poisson_ratio must lie in (0, 0.5), got {float(nu_c)!r}")
    return E, E / (2 * (1 + jnp.asarray(nu, dtype=float)))


def check_tendons(tendons: tuple):
    """The tendons, checked: at least one, each a `cf.Tendon`."""
    from ._tendons import Tendon

    if not tendons:
        raise ValueError(f"{WHERE}: tendons must not be empty")
    for k, t in enumerate(tendons):
        if not isinstance(t, Tendon):
            raise TypeError(f"{WHERE}: tendons[{k}] must be a cf.Tendon, got {type(t).__name__}")
    return tendons


def check_discs(discs, length) -> tuple[float, ...]:
    """The discs' arc lengths: a count k gives L/k … L."""
    if discs is None:
        return ()
    if isinstance(discs, (int, np.integer)) and not isinstance(discs, bool):
        if discs < 1:
            raise ValueError(f"{WHERE}: discs must be a positive count or arc lengths (m), got {discs}")
        return tuple(length * (k + 1) / int(discs) for k in range(int(discs)))
    try:
        at = np.asarray(discs, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{WHERE}: discs must be a count or arc lengths (m), got {discs!r}") from None
    if at.ndim != 1 or at.size == 0 or not np.all(np.isfinite(at)) or np.any(at <= 0) \
            or np.any(at > length * (1 + 1e-12)) or np.any(np.diff(at) <= 0):
        raise ValueError(f"{WHERE}: discs must be increasing arc lengths in (0, {length}] m, got {discs!r}")
    return tuple(float(a) for a in at)


def check_disc_friction(mu, n):
    mu = jnp.asarray(mu, dtype=float)
    if mu.ndim == 0:
        mu = jnp.full(n, mu)
    if mu.shape != (n,):
        raise ValueError(f"{WHERE}: disc_friction must be a scalar or one per tendon ({n},), got shape {mu.shape}")
    arr = concrete(mu)
    if arr is not None and not np.all(np.isfinite(arr)):
        raise ValueError(f"{WHERE}: disc_friction must be finite (the log of the tension kept per disc)")
    return mu
