"""Fixed-step integration as one `lax.scan`: `fixed_step_solve`, and the adjoint
strategy that selects it."""

import diffrax as dfx
import jax.lax as lax
import jax.numpy as jnp


class FixedStepAdjoint(dfx.AbstractAdjoint):
    """The adjoint strategy of a fixed-step integration that supports forward- and
    reverse-mode autodiff and their compositions.

    contforce's solvers read it as "integrate by `fixed_step_solve`": the fixed
    number of steps as one `lax.scan`, differentiable in both modes, with none of
    `diffeqsolve`'s loop bookkeeping. Passed to `diffrax.diffeqsolve` (a sampled
    backbone, or user code), it runs the solve as `diffrax.DirectAdjoint` does, which
    supports both modes too; it then needs a finite `max_steps`. Use it with
    `diffrax.ConstantStepSize` and `max_steps` equal to the number of steps.
    """

    def loop(self, **kwargs):
        if kwargs.get("max_steps") is None:
            raise ValueError("FixedStepAdjoint needs a finite max_steps (the number of steps).")
        return dfx.DirectAdjoint().loop(**kwargs)


def fixed_step_solve(solver: dfx.AbstractSolver, term: dfx.AbstractTerm, y0, args, num_steps: int,
                     t0: float = 0.0, t1: float = 1.0, save_steps: bool = False):
    """Integrate `term` from `t0` to `t1` in `num_steps` equal steps of `solver`, with
    diffrax's manual-stepping API (`solver.init`, `solver.step`) inside one `lax.scan`.

    Returns `(y1, ok)`: the state at `t1` and whether every step reported success;
    with `save_steps`, `(y1, ok, ys)`, `ys` the state after each step stacked on a
    leading axis of `num_steps` (its last entry is `y1`).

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
        return (y, state, ok & (result == dfx.RESULTS.successful)), (y if save_steps else None)

    steps = jnp.arange(num_steps, dtype=jnp.result_type(float))
    (y1, _, ok), ys = lax.scan(body, (y0, state0, jnp.array(True)), steps)
    return (y1, ok, ys) if save_steps else (y1, ok)


