r"""Sensor-accuracy studies: which force directions can be sensed, how accurate the
sensors must be, and where a sensor budget is best spent.

Sensors are independent, one σ per measured quantity, in the order of the
measurement's tangent space (`sensor_names(model)`; for the planar robot
$[x, y, \theta, \tau_1, \dots, \tau_n]$, SI: m, m, rad, N m): $Q = \mathrm{diag}(\sigma^2)$.
The first k σ's are the output's (the pose sensor's; k = J's rows), the rest the
actuators'.
Every quantity is a smooth function of σ, τ, F and the robot's parameters, and its
derivatives come from `jax.grad`/`jax.jacfwd` through the solver.

The *worst-direction force σ* at a configuration is $\sqrt{\lambda_{\max}(B)}$ for the
Cramér–Rao bound $B$ (d×d): the standard deviation that an efficient estimator
reaches along the least observable force direction. Resolving a force σ target "in
every direction" means this is at most the target.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from ..core import psd_solve, symmetrize
from ..core import Euclidean, ProductSpace


def sensor_names(model) -> tuple[str, ...]:
    """The name of each sensor σ, in order: the model's measurement components."""
    return model.measurement_space.names


def position_rows(model) -> int:
    """How many leading output rows are a position (m): the output's first part if it
    is a vector space, else all of them."""
    space = model.output_space
    first = space.parts[0] if isinstance(space, ProductSpace) else space
    return first.dim if isinstance(first, Euclidean) else space.dim


def _information_from_jacobians(J, C, sigmas):
    """Force information (d×d) with τ unknown, from J, C and sensor σ's.

    With z_p = g(τ, F) + v_p and z_τ = τ + v_τ, eliminating τ leaves
    z_p − J z_τ ≈ C F + (v_p − J v_τ), so the information is
    Cᵀ (R_p + J Σ_τ Jᵀ)⁻¹ C: the Schur complement of the joint information, in a
    form that stays well conditioned as the pose noise R_p goes to zero."""
    k = J.shape[0]
    R_p = jnp.diag(sigmas[:k] ** 2)
    S = R_p + (J * (sigmas[k:] ** 2)[None]) @ J.T
    return symmetrize(C.T @ psd_solve(S, C))


def _min_eig(M):
    return jnp.linalg.eigvalsh(M)[0]


def _bound_from_jacobians(J, C, sigmas):
    """The inverse of the force information, from the SVD of the whitened compliance
    W = L⁻¹C (S = LLᵀ as in `_information_from_jacobians`): B = V Σ⁻² Vᵀ, without
    forming WᵀW, whose condition is the square of W's (a wrench's forces and moments
    differ in scale by orders of magnitude)."""
    k = J.shape[0]
    S = jnp.diag(sigmas[:k] ** 2) + (J * (sigmas[k:] ** 2)[None]) @ J.T
    W = jax.scipy.linalg.solve_triangular(jnp.linalg.cholesky(symmetrize(S)), C, lower=True)
    d = C.shape[1]
    _, s, vt = jnp.linalg.svd(W, full_matrices=True)
    s2 = jnp.zeros(d, dtype=W.dtype).at[: s.shape[0]].set(s**2)  # fewer rows than d: unobservable directions
    return symmetrize((vt.T / jnp.maximum(s2, 1e-200)[None]) @ vt)


def worst_force_sigma_from_jacobians(J, C, sigmas) -> Float[Array, ""]:
    """√λ_max of the bound = 1/√λ_min of the force information, from precomputed J
    and C (cheap: no model solve); +inf where a force direction is unobservable."""
    lam = _min_eig(_information_from_jacobians(J, C, sigmas))
    return jnp.where(lam > 0, 1.0 / jnp.sqrt(jnp.where(lam > 0, lam, 1.0)), jnp.inf)


def _jacobians(model, tau, F):
    lin = model.linearize(jnp.asarray(tau, dtype=float), jnp.asarray(F, dtype=float))
    return lin.J, lin.C


def worst_force_sigma(model, tau: ArrayLike, F: ArrayLike, sigmas: ArrayLike) -> Float[Array, ""]:
    """The worst-direction force σ (N) from one measurement with sensor σ's `sigmas`
    (the measurement's tangent dimension), SI. Differentiable in every argument."""
    J, C = _jacobians(model, tau, F)
    return worst_force_sigma_from_jacobians(J, C, jnp.asarray(sigmas, dtype=float))


class SensableDirections(NamedTuple):
    """The force directions a configuration can and cannot sense.

    - `sigma` (d,): the bound's σ along its principal directions, best first (N);
    - `directions` (d, d): those directions as columns (unit force vectors);
    - `compliance_singular_values`: of C's position rows (m/N), largest first;
    - `compliance_directions` (d, ·): the force directions (columns) that move the
      tip most and least: the right singular vectors of C's position rows.
    """

    sigma: Float[Array, " d"]
    directions: Float[Array, "d d"]
    compliance_singular_values: Float[Array, " r"]
    compliance_directions: Float[Array, "d r"]


def sensable_directions(model, tau: ArrayLike, F: ArrayLike, sigmas: ArrayLike) -> SensableDirections:
    """The singular directions of the force-to-measurement map at (τ, F): of the
    compliance C alone, and of the bound with sensor noise σ's and τ unknown."""
    J, C = _jacobians(model, tau, F)
    return sensable_directions_from_jacobians(J, C, sigmas, position_rows(model))


def sensable_directions_from_jacobians(J, C, sigmas, position_rows: int | None = None) -> SensableDirections:
    """`sensable_directions` from precomputed J and C, whose first `position_rows`
    rows are the position's (default: all rows)."""
    B = _bound_from_jacobians(J, C, jnp.asarray(sigmas, dtype=float))
    vals, vecs = jnp.linalg.eigh(B)
    _, s, vt = jnp.linalg.svd(C[: C.shape[0] if position_rows is None else position_rows], full_matrices=False)
    return SensableDirections(jnp.sqrt(jnp.clip(vals, 0.0)), vecs, s, vt.T)


def workspace_grid(tau1: ArrayLike, tau2: ArrayLike) -> Float[Array, "G 2"]:
    """All (τ1, τ2) pairs of two 1-D ranges (a two-actuator workspace), τ1 varying
    fastest within each τ2 row: shape (len(tau2)·len(tau1), 2)."""
    t1, t2 = jnp.meshgrid(jnp.asarray(tau1, dtype=float), jnp.asarray(tau2, dtype=float))
    return jnp.stack([t1.ravel(), t2.ravel()], axis=-1)


class BoundMap(NamedTuple):
    """The bound over a grid of actuations (G points): `worst_sigma`, `best_sigma` (N),
    `worst_direction` (G, d) the least observable force direction, `J`, `C`."""

    worst_sigma: Float[Array, " G"]
    best_sigma: Float[Array, " G"]
    worst_direction: Float[Array, "G d"]
    J: Float[Array, "G k n"]
    C: Float[Array, "G k d"]


@eqx.filter_jit
def bound_map(model, taus: ArrayLike, F: ArrayLike, sigmas: ArrayLike) -> BoundMap:
    """The force bound's worst- and best-direction σ at every τ of `taus` (G, n)."""
    sig = jnp.asarray(sigmas, dtype=float)

    def one(tau):
        lin = model.linearize(tau, jnp.asarray(F, dtype=float))
        vals, vecs = jnp.linalg.eigh(_information_from_jacobians(lin.J, lin.C, sig))
        inv_sqrt = lambda v: jnp.where(v > 0, 1.0 / jnp.sqrt(jnp.where(v > 0, v, 1.0)), jnp.inf)
        return inv_sqrt(vals[0]), inv_sqrt(vals[-1]), vecs[:, 0], lin.J, lin.C

    w, b, d, J, C = jax.vmap(one)(jnp.asarray(taus, dtype=float))
    return BoundMap(w, b, d, J, C)


class Sensitivities(NamedTuple):
    """d(worst force σ)/d(sensor σ_i) (N per SI unit of σ_i) and the elasticities
    d log σ_F / d log σ_i (dimensionless: the % change of σ_F per % change of σ_i;
    they sum to 1, since σ_F is homogeneous of degree 1 in σ)."""

    worst_sigma: Float[Array, ""]
    gradient: Float[Array, " m"]
    elasticity: Float[Array, " m"]


def bound_sensitivities(model, tau, F, sigmas) -> Sensitivities:
    """Which sensor improvement buys most, at one configuration (by `jax.grad`)."""
    J, C = _jacobians(model, tau, F)
    return bound_sensitivities_from_jacobians(J, C, sigmas)


def bound_sensitivities_from_jacobians(J, C, sigmas) -> Sensitivities:
    """`bound_sensitivities` from precomputed J and C (J and C do not depend on σ)."""
    sig = jnp.asarray(sigmas, dtype=float)
    value, grad = jax.value_and_grad(lambda s: worst_force_sigma_from_jacobians(J, C, s))(sig)
    return Sensitivities(value, grad, grad * sig / value)


def _pose_scaled(sigmas, rows, k):
    return sigmas.at[:rows].multiply(k)


class RequiredAccuracy(NamedTuple):
    """The largest pose-sensor accuracy that resolves the target.

    `scale` k: the pose σ's (the output's: x, y, θ for the planar robot) must be at most k times the given ones (σ's of
    the actuators unchanged); `worst_sigma` the bound's worst σ at that k (equal to
    the target); `limit` the worst σ with a nearly perfect pose sensor (k = 1e-6); `feasible`
    False where even that misses the target (then `scale` is 0)."""

    scale: Float[Array, "..."]
    worst_sigma: Float[Array, "..."]
    limit: Float[Array, "..."]
    feasible: Float[Array, "..."]
    result: optx.RESULTS


def required_pose_scale_from_jacobians(J, C, sigmas, target) -> RequiredAccuracy:
    """Solve worst_σ(k) = target for the pose-noise scale k on log k ∈ [log 1e-6,
    log 1e6]: a coarse bisection brackets the root, then Newton's method (optimistix)
    polishes it to 1e-12. k = inf where even 1e6× the given pose σ's meet the target."""
    sig = jnp.asarray(sigmas, dtype=float)
    f = lambda k: worst_force_sigma_from_jacobians(J, C, _pose_scaled(sig, J.shape[0], k))
    lo, hi = jnp.log(1e-6), jnp.log(1e6)
    limit = f(jnp.exp(lo))
    feasible = limit < target
    unbounded = f(jnp.exp(hi)) <= target
    solvable = feasible & ~unbounded

    def residual(logk, _):
        # a dummy residual (root at 0) where no root lies in the bracket
        r = jnp.log(f(jnp.exp(logk))) - jnp.log(target)
        return jnp.where(solvable, r, logk)

    coarse = optx.root_find(residual, optx.Bisection(rtol=1e-3, atol=1e-3), 0.0, max_steps=200, throw=False,
                            options=dict(lower=lo, upper=hi))
    fine = optx.root_find(residual, optx.Newton(rtol=1e-12, atol=1e-12), coarse.value, max_steps=50, throw=False)
    k = jnp.where(feasible, jnp.where(unbounded, jnp.inf, jnp.exp(fine.value)), 0.0)
    result = optx.RESULTS.where(solvable, fine.result, optx.RESULTS.successful)
    worst = jnp.where(feasible, jnp.where(unbounded, f(jnp.exp(hi)), f(jnp.exp(fine.value))), limit)
    return RequiredAccuracy(k, worst, limit, feasible, result)


def required_pose_scale(model, tau, F, sigmas, target) -> RequiredAccuracy:
    """At one configuration: how accurate the pose sensor must be (see
    `RequiredAccuracy`) to resolve the force σ `target` (N) in every direction."""
    J, C = _jacobians(model, tau, F)
    return required_pose_scale_from_jacobians(J, C, sigmas, target)


def required_pose_scale_map(bmap: BoundMap, sigmas, target) -> RequiredAccuracy:
    """`required_pose_scale` at every point of a `bound_map` (vmapped Newton solves)."""
    return _required_map(bmap.J, bmap.C, jnp.asarray(sigmas, dtype=float), jnp.asarray(target, dtype=float))


@eqx.filter_jit
def _required_map(J, C, sigmas, target):
    return jax.vmap(lambda J_, C_: required_pose_scale_from_jacobians(J_, C_, sigmas, target))(J, C)


def sensor_cost(sigmas, weights) -> Float[Array, ""]:
    """The budget a sensor set costs: Σ w_i / σ_i² (an information-like cost: halving
    a σ costs four times as much)."""
    return jnp.sum(jnp.asarray(weights) / jnp.asarray(sigmas) ** 2)


class Allocation(NamedTuple):
    """An optimal split of a sensor budget: `sigmas` (m,) SI, `share` the fraction of
    the budget each sensor gets, `objective` the mean worst-direction force σ over
    the configurations (N), `baseline` the same for the given σ's (same cost), and the
    optimiser's `result` and `num_steps`."""

    sigmas: Float[Array, " m"]
    share: Float[Array, " m"]
    objective: Float[Array, ""]
    baseline: Float[Array, ""]
    result: optx.RESULTS
    num_steps: Array


@eqx.filter_jit
def allocate_budget(Js, Cs, sigmas, weights, *, rtol=1e-8, atol=1e-10, max_steps=500) -> Allocation:
    """Spread the budget of `sigmas` (its `sensor_cost`) over the sensors to minimise
    the mean worst-direction force σ over configurations (J, C stacked, (G, k, n) and
    (G, k, d)). The budget constraint holds exactly: 1/σ_i² = budget·share_i/w_i with
    share = softmax(logits); the logits are found by BFGS (optimistix)."""
    sig = jnp.asarray(sigmas, dtype=float)
    w = jnp.asarray(weights, dtype=float)
    budget = sensor_cost(sig, w)
    Js, Cs = jnp.atleast_3d(Js), jnp.atleast_3d(Cs)

    def sig_of(logits):
        share = jax.nn.softmax(logits)
        return jnp.sqrt(w / (budget * share)), share

    def objective(logits, _):
        s, _ = sig_of(logits)
        vals = jax.vmap(lambda J, C: worst_force_sigma_from_jacobians(J, C, s))(Js, Cs)
        return jnp.log(jnp.mean(vals))

    start = jnp.log(w / sig**2 / budget)  # the given σ's
    sol = optx.minimise(objective, optx.BFGS(rtol=rtol, atol=atol), start, max_steps=max_steps, throw=False)
    s, share = sig_of(sol.value)
    return Allocation(s, share, jnp.exp(objective(sol.value, None)), jnp.exp(objective(start, None)),
                      sol.result, sol.stats["num_steps"])
