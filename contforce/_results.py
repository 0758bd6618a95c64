"""Status codes returned by contforce's solvers (never raised inside jit/vmap)."""

import equinox.internal as eqxi


class RESULTS(eqxi.Enumeration):
    """The outcome of a solve. Each member's value is its own error message.

    Compare with `==` (works on traced and batched values), e.g.
    `sol.result == cf.RESULTS.successful`; `cf.RESULTS[sol.result]` gives the message
    of a concrete (non-batched) result.
    """

    successful = ""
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
        "contforce: the shooting solver produced a non-finite value (a NaN or inf input, "
        "or a diverging integration); the pose is not valid."
    )
    integration_failed = (
        "contforce: the fixed-step integration of the rod did not complete "
        "(diffrax reported a failure); the pose is not valid."
    )
