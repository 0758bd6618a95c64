"""Fixed-step explicit Runge--Kutta solvers for diffrax: the stages written out in
straight-line code (`UnrolledRungeKutta`) or run in a loop (`LoopedRungeKutta`)."""

from collections.abc import Callable
from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax.lax as lax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np


class AbstractExplicitRungeKutta(dfx.AbstractSolver):
    """An explicit Runge--Kutta method of a given Butcher tableau, fixed step, for
    `diffrax.diffeqsolve` with `diffrax.ConstantStepSize` and for `fixed_step_solve`.
    Its subclasses differ only in how a step evaluates its stages.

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
            raise ValueError(f"{type(self).__name__} needs an explicit Butcher tableau.")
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


class UnrolledRungeKutta(AbstractExplicitRungeKutta):
    """An explicit Runge--Kutta method whose stages are written out in straight-line
    code, for use with `diffrax.diffeqsolve` and `diffrax.ConstantStepSize`.

    diffrax's own Runge--Kutta solvers loop over their stages with an inner
    `while_loop` (so that they support implicit stages, SDEs and memory-efficient
    reverse mode). For a small, non-stiff ODE such as the planar rod that loop is
    where almost all of the time goes on a CPU: every stage is a separate kernel
    launch. Unrolling the stages lets XLA fuse a whole step into a few kernels, and
    it keeps forward- and reverse-mode autodiff (through `diffrax.DirectAdjoint`)
    working.

    Dense output is the cubic Hermite interpolant built from the step's end points
    and end slopes (for first-same-as-last tableaus the end slope is the last stage,
    so it costs nothing). Arguments: those of `AbstractExplicitRungeKutta`.
    """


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


class LoopedRungeKutta(AbstractExplicitRungeKutta):
    """`UnrolledRungeKutta`'s explicit method with its stages in a `lax.fori_loop`
    instead of straight-line code: the vector field is traced and compiled once per
    step instead of once per stage. For a large vector field (the spatial rod: a few
    hundred operations) this makes the program smaller and faster to compile, at the
    cost of a loop iteration per stage; for a small one (the planar rod) the unrolled
    form runs faster. Arguments: those of `AbstractExplicitRungeKutta`.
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
