"""A fixed-step explicit Runge--Kutta solver for diffrax with its stages unrolled, and
the adjoint that runs a fixed-step solve as one `lax.scan`."""

from collections.abc import Callable
from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax.lax as lax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np


class UnrolledRungeKutta(dfx.AbstractSolver):
    """An explicit Runge--Kutta method whose stages are written out in straight-line
    code, for use with `diffrax.diffeqsolve` and `diffrax.ConstantStepSize`.

    diffrax's own Runge--Kutta solvers loop over their stages with an inner
    `while_loop` (so that they support implicit stages, SDEs and memory-efficient
    reverse mode). For a small, non-stiff ODE such as the planar rod that loop is
    where almost all of the time goes on a CPU: every stage is a separate kernel
    launch. Unrolling the stages lets XLA fuse a whole step into a few kernels,
    which makes one shooting integration about ten times faster, and it keeps
    forward- and reverse-mode autodiff (through `diffrax.DirectAdjoint`) working.

    Dense output is the cubic Hermite interpolant built from the step's end points
    and end slopes (for first-same-as-last tableaus the end slope is the last stage,
    so it costs nothing).

    **Arguments:**

    - `tableau`: a `diffrax.ButcherTableau` of an explicit method, for example
        `diffrax.Tsit5.tableau` (the default) or `diffrax.Dopri8.tableau`.
    - `method_order`: the order of the method's solution.
    """

    c: tuple[float, ...] = eqx.field(static=True)
    a_lower: tuple[tuple[float, ...], ...] = eqx.field(static=True)
    b_sol: tuple[float, ...] = eqx.field(static=True)
    fsal: bool = eqx.field(static=True)
    method_order: int = eqx.field(static=True)

    term_structure: ClassVar = dfx.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., dfx.AbstractLocalInterpolation]] = (
        dfx.ThirdOrderHermitePolynomialInterpolation.from_k
    )

    def __init__(self, tableau: dfx.ButcherTableau = dfx.Tsit5.tableau, method_order: int = 5):
        if tableau.implicit:
            raise ValueError("UnrolledRungeKutta needs an explicit Butcher tableau.")
        # Plain Python floats: hashable (a static field) and folded into the code.
        self.c = tuple(float(v) for v in np.asarray(tableau.c))
        self.a_lower = tuple(tuple(float(v) for v in np.asarray(a)) for a in tableau.a_lower)
        self.b_sol = tuple(float(v) for v in np.asarray(tableau.b_sol))
        self.fsal = bool(tableau.fsal)
        self.method_order = int(method_order)

    def order(self, terms):
        del terms
        return self.method_order

    def init(self, terms, t0, t1, y0, args):
        del t1
        return terms.vf(t0, y0, args)

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del made_jump
        h = t1 - t0
        f0 = solver_state
        stages = [f0]
        for c_i, a_i in zip(self.c, self.a_lower):
            y_i = _combine(y0, h, a_i, stages)
            stages.append(terms.vf(t0 + c_i * h, y_i, args))
        y1 = _combine(y0, h, self.b_sol, stages)
        f1 = stages[-1] if self.fsal else terms.vf(t1, y1, args)
        k = jtu.tree_map(lambda a, b: jnp.stack([a * h, b * h]), f0, f1)
        dense_info = dict(y0=y0, y1=y1, k=k)
        return y1, None, dense_info, f1, dfx.RESULTS.successful


def _combine(y0, h, coefficients, stages):
    """`y0 + h * sum_j coefficients[j] * stages[j]`, skipping zero coefficients."""
    pairs = [(a, s) for a, s in zip(coefficients, stages) if a != 0]

    def leaf(y, *ks):
        increment = sum(a * k for (a, _), k in zip(pairs, ks))
        return y + h * increment

    return jtu.tree_map(leaf, y0, *[s for _, s in pairs])


class FixedStepAdjoint(dfx.AbstractAdjoint):
    """A diffrax adjoint for fixed-step solves that supports forward- and reverse-mode
    autodiff (and their compositions) at the cost of a plain loop.

    `diffrax.diffeqsolve` runs its steps in a while loop. Forward mode differentiates
    any while loop, but reverse mode needs to know how many steps to store, so
    `diffrax.DirectAdjoint` (the adjoint that supports both) runs a "bounded" loop:
    nested scans with a conditional around every step, rounded up to a power of 16
    steps. For a fixed number of steps none of that is needed. This adjoint runs the
    solve as one `lax.scan` of exactly `max_steps` iterations; an iteration after the
    solve has reached `t1` (none, when `max_steps` is the number of steps) is computed
    and discarded by a select. `lax.scan` is differentiable in both modes, so this is
    `DirectAdjoint`'s capability at the speed of `diffrax.ForwardMode`'s while loop.

    Use it with `diffrax.ConstantStepSize` (or `StepTo`) and `max_steps` set to the
    number of steps: with an adaptive step size it still works, but always costs
    `max_steps` steps. Saving at `SaveAt(ts=...)` runs the inner save loop the same
    way, `len(ts)` iterations per step.
    """

    def loop(self, *, solver, max_steps, throw, passed_solver_state, passed_controller_state, **kwargs):
        del throw, passed_solver_state, passed_controller_state
        if max_steps is None:
            raise ValueError("FixedStepAdjoint needs a finite max_steps (the number of steps).")
        return self._loop(
            solver=solver,
            max_steps=max_steps,
            inner_while_loop=_scan_while_loop,
            outer_while_loop=_scan_while_loop,
            **kwargs,
        )


def _scan_while_loop(cond_fun, body_fun, init_val, *, max_steps, buffers=None, **kwargs):
    """`lax.while_loop(cond_fun, body_fun, init_val)` with at most `max_steps`
    iterations, as a `lax.scan` (differentiable in both modes): an iteration whose
    condition is false leaves the carry unchanged."""
    del buffers, kwargs  # the in-place buffers of equinox's loops: plain arrays here

    def step(val, _):
        keep = cond_fun(val)
        new = body_fun(val)
        return jtu.tree_map(lambda a, b: jnp.where(keep, a, b), new, val), None

    return lax.scan(step, init_val, length=max_steps)[0]


def fixed_step_solve(solver: dfx.AbstractSolver, term: dfx.AbstractTerm, y0, args, num_steps: int,
                     t0: float = 0.0, t1: float = 1.0):
    """Integrate `term` from `t0` to `t1` in `num_steps` equal steps of `solver`, with
    diffrax's manual-stepping API (`solver.init`, `solver.step`) inside one `lax.scan`.

    Returns `(y1, ok)`: the state at `t1` and whether every step reported success.

    It is the computation `diffeqsolve(..., ConstantStepSize(), adjoint=FixedStepAdjoint(),
    max_steps=num_steps, saveat=SaveAt(t1=True))` performs, without the solve loop's
    bookkeeping (saving, events, step-size control, progress): the traced program is
    the solver's step and nothing else, which makes it several times cheaper to trace,
    transform (`jax.jvp`, `jax.vmap`, `jax.grad`) and compile. `lax.scan` is
    differentiable in both modes. The shooting solver uses it for every integration
    under `FixedStepAdjoint`.
    """
    h = (t1 - t0) / num_steps
    state0 = solver.init(term, t0, t0 + h, y0, args)

    def body(carry, i):
        y, state, ok = carry
        ti = t0 + i * h
        y, _, _, state, result = solver.step(term, ti, ti + h, y, args, state, made_jump=False)
        return (y, state, ok & (result == dfx.RESULTS.successful)), None

    steps = jnp.arange(num_steps, dtype=jnp.result_type(float))
    (y1, _, ok), _ = lax.scan(body, (y0, state0, jnp.array(True)), steps)
    return y1, ok


class LoopedRungeKutta(UnrolledRungeKutta):
    """`UnrolledRungeKutta`'s explicit method with its stages in a `lax.fori_loop`
    instead of straight-line code: the vector field is traced and compiled once per
    step instead of once per stage. For a large vector field (the spatial rod: a few
    hundred operations) this makes the program several times smaller and faster to
    compile, at the cost of a loop iteration per stage; for a small one (the planar
    rod) the unrolled form is faster.
    """

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del made_jump
        h = t1 - t0
        f0 = solver_state
        num = len(self.c) + 1
        dtype = jnp.result_type(*jtu.tree_leaves(y0))
        a = np.zeros((num, num))
        for i, row in enumerate(self.a_lower):
            a[i + 1, : len(row)] = row
        a = jnp.asarray(a, dtype=dtype)
        c = jnp.asarray((0.0, *self.c), dtype=dtype)
        ks = jtu.tree_map(lambda f: jnp.zeros((num, *jnp.shape(f)), dtype=f.dtype).at[0].set(f), f0)

        def stage(i, ks):
            y_i = jtu.tree_map(lambda y, k: y + h * sum(a[i, j] * k[j] for j in range(num - 1)), y0, ks)
            f_i = terms.vf(t0 + c[i] * h, y_i, args)
            return jtu.tree_map(lambda k, f: k.at[i].set(f), ks, f_i)

        ks = lax.fori_loop(1, num, stage, ks)
        y1 = jtu.tree_map(lambda y, k: y + h * sum(b_j * k[j] for j, b_j in enumerate(self.b_sol) if b_j), y0, ks)
        f1 = jtu.tree_map(lambda k: k[-1], ks) if self.fsal else terms.vf(t1, y1, args)
        k = jtu.tree_map(lambda a_, b_: jnp.stack([a_ * h, b_ * h]), f0, f1)
        dense_info = dict(y0=y0, y1=y1, k=k)
        return y1, None, dense_info, f1, dfx.RESULTS.successful
