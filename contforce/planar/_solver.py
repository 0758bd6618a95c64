"""The planar shooting solver's settings (a strategy object, the robot's `solver`)."""

import diffrax as dfx
import equinox as eqx
import optimistix as optx

from ..numerics import ConjugatePointTest, FixedStepAdjoint, UnrolledRungeKutta


class ShootingSolver(eqx.Module):
    """Settings of the shooting solver (a strategy object, passed as `solver=`).

    **Arguments:**

    - `ode_solver`: the diffrax solver for each segment (fixed step). Default: the
        stage-unrolled Tsit5 tableau.
    - `steps_per_segment`: fixed number of steps per segment. The default, 12, keeps
        the tip-pose error below 1e-10 m for the paper's robot with |τ| ≤ 20 mN m and
        |F| ≤ 50 mN (against a SciPy DOP853 solution at rtol 1e-13; the test suite
        checks it).
    - `root_finder`: the optimistix root finder on u(0). Default
        `optimistix.Newton(rtol=1e-10, atol=1e-10)`.
    - `max_newton_steps`: the most Newton iterations before reporting
        `RESULTS.newton_max_steps_reached`.
    - `newton_adjoint`: the diffrax adjoint of the integrations inside the Newton
        iterations. These are never differentiated by the user (the root's derivative
        comes from the implicit function theorem), only linearised in u(0) by Newton.
        Default `FixedStepAdjoint()`; `diffrax.ForwardMode()` also works.
    - `ode_adjoint`: the diffrax adjoint of every integration that user-level autodiff
        sees: the integration at the root, with the implicit function theorem's
        tangents. `FixedStepAdjoint()` (default) supports `jax.jacfwd`, `jax.grad` and
        their compositions (e.g. `jax.grad` of a function of J and C);
        `diffrax.DirectAdjoint()` does too, several times slower;
        `diffrax.ForwardMode()` supports forward mode only.
    - `stability`: `None` (the default): the equilibrium is returned unchecked.
        `cf.ConjugatePointTest()`: every solve also checks the equilibrium's elastic
        stability and returns `RESULTS.unstable` where it fails (past a buckling load:
        a straight rod under a compressive tip force beyond Euler's load π²EI/4L²); one more
        forward pass with two tangents.

    Under `FixedStepAdjoint` an integration is not a `diffrax.diffeqsolve` call but the
    same steps of `ode_solver` through diffrax's manual-stepping API
    (`fixed_step_solve`, one `lax.scan` per segment): the same numbers, with less to
    trace and compile. Other adjoints, and the sampled backbone (`curve_points`), go
    through `diffeqsolve`.
    """

    ode_solver: dfx.AbstractSolver = UnrolledRungeKutta()
    steps_per_segment: int = eqx.field(static=True, default=12)
    root_finder: optx.AbstractRootFinder = optx.Newton(rtol=1e-10, atol=1e-10)
    max_newton_steps: int = eqx.field(static=True, default=20)
    newton_adjoint: dfx.AbstractAdjoint = FixedStepAdjoint()
    ode_adjoint: dfx.AbstractAdjoint = FixedStepAdjoint()
    stability: ConjugatePointTest | None = None

    def __check_init__(self):
        if self.stability is not None and not isinstance(self.stability, ConjugatePointTest):
            raise ValueError(f"ShootingSolver: stability must be None or contforce.ConjugatePointTest(), "
                             f"got {self.stability!r}")
        if self.steps_per_segment < 1:
            raise ValueError("ShootingSolver: steps_per_segment must be >= 1")
        if self.max_newton_steps < 1:
            raise ValueError("ShootingSolver: max_newton_steps must be >= 1")
