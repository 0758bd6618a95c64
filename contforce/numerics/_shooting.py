r"""The shooting core that every rod model solves with: a root find on the unknown
base state $x$ of a boundary-value problem, with the implicit function theorem for
its derivatives.

A model describes its problem by one function,

    integrate(x, params, config) -> ((residual, outputs), ok)

the rod integrated from the base state `x`: the tip boundary-condition residual
(zero at the solution), whatever else the model reads off the rod (`outputs`, any
pytree: the tip pose, sampled points) and whether every integration succeeded.
`params` is a `ShootingParams`; `config` is the model's static, hashable
configuration (integration steps, solver settings).

At the root $x^*(\theta)$ of $r(x, \theta) = 0$ the derivatives are
$\dot x = -r_x^{-1} r_\theta \dot\theta$ and, for every output $y(x, \theta)$,
$\dot y = y_\theta \dot\theta + y_x \dot x$ (custom JVP rules, in forward and
reverse mode and to any order, never through Newton's iterations). The slopes in
$x$ and in `ShootingParams.fast` come from one vmapped forward pass whatever the
number of tangent directions; `slow` parameters cost one more forward pass, and only
when they are differentiated; `tip` values enter the residual alone, as
$r = r_\text{rod} - \text{tip}$, and so cost no integration. For a scalar base
state (the planar rod's u(0)) Newton's slope is one plain forward pass, and the
derivatives at the root one pass of forward mode in the parameters of a function
whose value already carries the slopes in x.
"""

from __future__ import annotations

import functools as ft
from collections.abc import Callable, Hashable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.custom_derivatives import SymbolicZero

from ..core import RESULTS, is_concrete, raise_if_failed


class ShootingParams(NamedTuple):
    """The differentiable inputs of a shooting problem.

    - `fast`: a flat array (or None) whose tangents ride along with the base state's
        in one vmapped forward pass (the actuation, a tip load that enters the rod).
    - `slow`: any pytree (the robot's parameters, distributed loads): differentiated
        by one further forward pass, only when its tangent is not zero.
    - `tip`: an array of the residual's shape (or None) that the model subtracts
        from the residual and uses nowhere else (a tip wrench in the world frame): its
        derivative is $-I$, no integration.
    """

    fast: Any
    slow: Any
    tip: Any = None


class ShootingProblem(NamedTuple):
    """The static description of a shooting problem (hashable: it is the custom JVP
    rules' non-differentiable argument).

    - `integrate`: the model's function `(x, params, config) -> ((residual,
        outputs), ok)`.
    - `config`: the configuration of the solution at the root and of its derivatives.
    - `newton_config`: the configuration of the residual inside Newton's iterations
        (never differentiated by a user; it may integrate differently).
    - `slope_config`: the configuration of Newton's slope $r_x$: equal to
        `newton_config` for the exact slope (shared with the residual's pass), or a
        cheaper integration (the slope's error then slows Newton, never moves the
        root).
    - `root_finder`, `max_steps`: the optimistix root finder and its iteration limit.
    - `retry_finder`: a root finder to retry with, from the same guess and on the
        exact slope, where the first root find failed (or None). Vmapped, the retry
        runs only while a lane of the batch needs it.
    """

    integrate: Callable
    config: Hashable
    newton_config: Hashable
    slope_config: Hashable
    root_finder: optx.AbstractRootFinder
    max_steps: int
    retry_finder: optx.AbstractRootFinder | None = None


class Shot(NamedTuple):
    """The raw outcome of `shoot` (before `shooting_result` and `mask_failed`)."""

    value: Any  # the base state x*
    residual: Any
    outputs: Any
    ok: Any  # every integration at the root succeeded
    root_result: optx.RESULTS
    num_steps: Any


# --------------------------------------------------------------------------------------
# Tangent plumbing
# --------------------------------------------------------------------------------------


def _is_zero(t) -> bool:
    return isinstance(t, SymbolicZero)


def all_zero(tree) -> bool:
    """Whether every tangent in `tree` is a symbolic zero."""
    return all(_is_zero(t) for t in jax.tree_util.tree_leaves(tree, is_leaf=_is_zero))


def instantiate_zeros(tangent, primal):
    """Replace symbolic-zero tangents with explicit zeros of the primal's shape (float0
    for an integer or boolean primal, such as a traced candidate index)."""

    def zeros(p):
        p = jnp.asarray(p)
        if jnp.issubdtype(p.dtype, jnp.inexact):
            return jnp.zeros_like(p)
        return np.zeros(p.shape, dtype=jax.dtypes.float0)

    return jax.tree_util.tree_map(
        lambda t, p: zeros(p) if _is_zero(t) else t, tangent, primal, is_leaf=_is_zero
    )


def _float0(xs):
    return tuple(
        jax.tree_util.tree_map(lambda x: np.zeros(jnp.shape(x), dtype=jax.dtypes.float0), x) for x in xs
    )


def _apply(J, x_dot):
    """J ẋ for a Jacobian J of shape (*out, *x)."""
    return jnp.tensordot(J, x_dot, axes=jnp.ndim(x_dot))


# --------------------------------------------------------------------------------------
# Newton's residual and slope
# --------------------------------------------------------------------------------------


def _residual(x, params, problem, config):
    return problem.integrate(x, params, config)[0][0]


def _residual_and_slope(x, params, problem: ShootingProblem):
    """The residual and Newton's slope in x from one vmapped forward pass (the exact
    slope shares its primal with the residual; an approximate one is a second,
    cheaper pass)."""
    if problem.slope_config is problem.newton_config or problem.slope_config == problem.newton_config:
        if jnp.ndim(x) == 0:  # one tangent: a plain forward pass
            return jax.jvp(lambda y: _residual(y, params, problem, problem.newton_config), (x,),
                           (jnp.ones_like(x),))

        def residual(y):
            r = _residual(y, params, problem, problem.newton_config)
            return r, r

        J, r = jax.jacfwd(residual, has_aux=True)(x)
        return r, J
    r = _residual(x, params, problem, problem.newton_config)
    J = jax.jacfwd(lambda y: _residual(y, params, problem, problem.slope_config))(x)
    return r, J


@ft.partial(jax.custom_jvp, nondiff_argnums=(2,))
def _newton_residual(x, params, problem):
    return _residual(x, params, problem, problem.newton_config)


def _newton_residual_jvp(problem, primals, tangents):
    """Newton linearises the residual in x once per iteration: this rule makes that
    one pass (value and slope), so that the linear map left to Newton is a matrix
    product. Parameter tangents (never from Newton) cost one more forward pass."""
    x, params = primals
    x_dot, params_dot = tangents
    r, J = _residual_and_slope(x, params, problem)
    r_dot = _apply(J, instantiate_zeros(x_dot, x))
    if not all_zero(params_dot):
        _, r_p = jax.jvp(lambda p: _residual(x, p, problem, problem.newton_config), (params,),
                         (instantiate_zeros(params_dot, params),))
        r_dot = r_dot + r_p
    return r, r_dot


_newton_residual.defjvp(_newton_residual_jvp, symbolic_zeros=True)


# --------------------------------------------------------------------------------------
# The root find
# --------------------------------------------------------------------------------------


def _root_find(problem: ShootingProblem, params, guess):
    sol = optx.root_find(
        lambda x, p: _newton_residual(x, p, problem),
        problem.root_finder,
        guess,
        params,
        max_steps=problem.max_steps,
        throw=False,
    )
    return sol.value, sol.result, sol.stats["num_steps"]


def _find(problem: ShootingProblem, params, guess):
    """The root find, retried by `retry_finder` on the exact slope where it failed:
    `(x*, optx result, num_steps)` (`num_steps` counts both)."""
    x, result, num_steps = _root_find(problem, params, guess)
    if problem.retry_finder is None:
        return x, result, num_steps
    exact = problem._replace(slope_config=problem.newton_config, root_finder=problem.retry_finder,
                             retry_finder=None)

    def retry(carry):
        _, _, steps, failed = carry
        # Everything the retry computes depends on the loop-invariant params and guess
        # alone: tied to the carry here, or XLA's loop-invariant code motion hoists the
        # exact slope at the guess out of the loop and runs it on every call.
        arrays, rest = eqx.partition((params, guess), eqx.is_array)
        arrays, _ = jax.lax.optimization_barrier((arrays, failed))
        p, g = eqx.combine(arrays, rest)
        x, result, more = _root_find(exact, p, g)
        return x, result, steps + more, jnp.zeros((), bool)

    # A while loop, not a cond: vmapped, a cond would run the retry for every lane, a
    # while loop only while some lane needs it (and never where none failed).
    failed = result != optx.RESULTS.successful
    x, result, num_steps, _ = jax.lax.while_loop(lambda c: c[3], retry, (x, result, num_steps, failed))
    return x, result, num_steps


def _tangents_at(problem: ShootingProblem, params: ShootingParams, params_dot: ShootingParams, x):
    """The implicit function theorem at the root x: `((outputs, ok), (x_dot,
    outputs_dot))`, `outputs` being `(residual, model outputs)`. Linear in the
    tangents and differentiable again (x comes from `_root`, differentiable by the same
    rule)."""
    if jnp.ndim(x) == 0:
        return _scalar_tangents_at(problem, params, params_dot, x)
    fast, slow, tip = params
    fast_dot, slow_dot, tip_dot = params_dot
    with_fast = fast is not None and not _is_zero(fast_dot)
    shape = jnp.shape(x)
    n = int(np.prod(shape))

    def outputs(z):
        f = z[n:] if with_fast else fast
        out, ok = problem.integrate(z[:n].reshape(shape), ShootingParams(f, slow, tip), problem.config)
        return out, (out, ok)

    flat = jnp.reshape(x, (n,))
    z = jnp.concatenate([flat, fast]) if with_fast else flat
    slopes, (out, ok) = jax.jacfwd(outputs, has_aux=True)(z)
    out_x = jax.tree_util.tree_map(lambda y: y[..., :n], slopes)
    out_p = jax.tree_util.tree_map(jnp.zeros_like, out)
    if with_fast:
        out_p = jax.tree_util.tree_map(lambda acc, y: acc + y[..., n:] @ fast_dot, out_p, slopes)
    if not all_zero(slow_dot):
        _, o = jax.jvp(lambda s: problem.integrate(x, ShootingParams(fast, s, tip), problem.config)[0],
                       (slow,), (instantiate_zeros(slow_dot, slow),))
        out_p = jax.tree_util.tree_map(jnp.add, out_p, o)
    if tip is not None and not _is_zero(tip_dot):
        out_p = (out_p[0] - tip_dot, *out_p[1:])
    r_x = jnp.reshape(out_x[0], (n, n))
    r_p = jnp.reshape(out_p[0], (n,))
    flat_dot = -r_p / r_x[0, 0] if n == 1 else -jnp.linalg.solve(r_x, r_p)
    out_dot = jax.tree_util.tree_map(lambda yp, yx: yp + yx @ flat_dot, out_p, out_x)
    return (out, ok), (flat_dot.reshape(shape), out_dot)


def _scalar_tangents_at(problem: ShootingProblem, params: ShootingParams, params_dot: ShootingParams, x):
    """`_tangents_at` for a scalar base state, from one integration: forward mode in
    the parameters of a function whose value already carries the slopes in x (a unit
    tangent in x), so that every output's derivative in x rides along with its value."""
    tip, tip_dot = params.tip, params_dot.tip
    dot = ShootingParams(params_dot.fast, params_dot.slow, None if tip is None else jnp.zeros_like(tip))

    def with_slope(p):
        out, out_x, ok = jax.jvp(lambda u: problem.integrate(u, p, problem.config), (x,), (jnp.ones_like(x),),
                                 has_aux=True)
        return (out, out_x), ok

    (out, out_x), (out_p, _), ok = jax.jvp(with_slope, (params,), (instantiate_zeros(dot, params),), has_aux=True)
    if tip is not None and not _is_zero(tip_dot):
        out_p = (out_p[0] - tip_dot, *out_p[1:])
    x_dot = -out_p[0] / out_x[0]
    out_dot = jax.tree_util.tree_map(lambda yp, yx: yp + yx * x_dot, out_p, out_x)
    return (out, ok), (x_dot, out_dot)


@ft.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _root(problem: ShootingProblem, params, guess):
    """`(x*, optx result, num_steps)`: the root alone, differentiated by the implicit
    function theorem (so that `_solve_at_root`'s rule, which uses x*, is itself
    differentiable: second derivatives, `jax.grad` of a function of J and C)."""
    return _find(problem, params, guess)


def _root_jvp(problem, primals, tangents):
    params, guess = primals
    params_dot, _ = tangents
    x, result, num_steps = _root(problem, params, jax.lax.stop_gradient(guess))
    _, (x_dot, _) = _tangents_at(problem, params, params_dot, x)
    return (x, result, num_steps), (x_dot, *_float0((result, num_steps)))


_root.defjvp(_root_jvp, symbolic_zeros=True)


@ft.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _solve_at_root(problem: ShootingProblem, params, guess):
    x, result, num_steps = _root(problem, params, guess)
    out, ok = problem.integrate(x, params, problem.config)
    return x, out, ok, result, num_steps


def _solve_at_root_jvp(problem, primals, tangents):
    params, guess = primals
    params_dot, _ = tangents
    x, result, num_steps = _root(problem, params, jax.lax.stop_gradient(guess))
    (out, ok), (x_dot, out_dot) = _tangents_at(problem, params, params_dot, x)
    return (x, out, ok, result, num_steps), (x_dot, out_dot, *_float0((ok, result, num_steps)))


_solve_at_root.defjvp(_solve_at_root_jvp, symbolic_zeros=True)


# --------------------------------------------------------------------------------------
# The entry point and its result
# --------------------------------------------------------------------------------------


def shoot(problem: ShootingProblem, params: ShootingParams, guess) -> Shot:
    """Solve the boundary-value problem by shooting from `guess` (not differentiated).

    **Returns:** a `Shot`: the root, the residual and outputs there, whether the
    integrations at the root succeeded, the root finder's result and its iterations.
    Differentiable (forward and reverse mode, any order) by the implicit function
    theorem. Never raises; `shooting_result` maps the outcome to a `RESULTS`.
    """
    x, (residual, outputs), ok, root_result, num_steps = _solve_at_root(
        problem, params, jax.lax.stop_gradient(guess))
    return Shot(x, residual, outputs, ok, root_result, num_steps)


def shooting_result(root_result: optx.RESULTS, ok, *values) -> RESULTS:
    """The `RESULTS` of a shot: the root finder's outcome, then `integration_failed`
    where an integration did not complete, then `nonfinite` where any of `values` (a
    pytree each) is NaN or inf."""
    result = RESULTS.where(
        root_result == optx.RESULTS.successful,
        RESULTS.successful,
        RESULTS.where(
            root_result == optx.RESULTS.nonlinear_max_steps_reached,
            RESULTS.newton_max_steps_reached,
            RESULTS.newton_failed,
        ),
    )
    result = RESULTS.where(ok, result, RESULTS.integration_failed)
    leaves = jax.tree_util.tree_leaves(values)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in leaves])) if leaves else True
    return RESULTS.where(finite, result, RESULTS.nonfinite)


def mask_failed(result: RESULTS, tree):
    """`tree` with every array NaN where `result` is not successful: a failed solve
    can never pass for a valid value."""
    failed = result != RESULTS.successful
    return jax.tree_util.tree_map(lambda v: jnp.where(failed, jnp.nan, v), tree)


def call_with_throw(fn: Callable, *args, throw: bool, result_of: Callable, **kwargs):
    """`fn(*args, throw=throw, **kwargs)`, the eager way where it can be.

    Outside jit, vmap and autodiff (concrete arguments) a `throw=True` call runs the
    `throw=False` program (one compiled program for both) and raises in Python with
    the message and error type that `throw=True` raises inside jit
    (`equinox.EquinoxRuntimeError`; `result_of(output)` gives the result to check).
    `throw` is passed to `fn` only when True, so that the default keeps one cache key.
    """
    if not throw:
        return fn(*args, **kwargs)
    if is_concrete(args, kwargs):
        out = fn(*args, **kwargs)
        raise_if_failed(result_of(out))
        return out
    return fn(*args, throw=True, **kwargs)
