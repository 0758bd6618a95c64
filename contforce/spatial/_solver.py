"""The spatial shooting solver's settings (a strategy object, the robot's `solver`)."""

import diffrax as dfx
import equinox as eqx
import optimistix as optx

from ..numerics import ConjugatePointTest, LoopedRungeKutta


class SpatialSolver(eqx.Module):
    """Settings of the spatial shooting solver (a strategy object, the robot's `solver`).

    **Arguments:**

    - `ode_solver`: the fixed-step diffrax solver; default Tsit5 with its stages in a
        loop (`LoopedRungeKutta`: half the compile time of the unrolled stages for this
        vector field, for about a third more run time; `UnrolledRungeKutta()` is the
        other choice).
    - `steps`: the number of steps over the whole backbone; each piece between cuts
        (terminations, point loads, samples) gets its share by length, at least
        `min_piece_steps`. The default, 24, keeps the tip within 1e-10 m of a SciPy
        DOP853 solution at rtol 1e-12 over the default robot's envelope.
    - `min_piece_steps`: the fewest steps of a piece.
    - `root_finder`: optimistix root finder on the base wrench; default
        `optimistix.Newton(rtol=1e-10, atol=1e-10)` (atol in N and N m).
    - `max_newton_steps`: the most iterations before `RESULTS.newton_max_steps_reached`.
    - `kink_iterations`: Newton iterations of the implicit kink-force jump at a
        termination that other tendons continue past (quadratic; 3 reach round-off).
    - `jacobian_steps`: `None` (the default): Newton's slope is the exact Jacobian of
        the residual (quadratic convergence). An integer: the Jacobian of a coarser
        integration with that many steps (each piece its share, at least one). The
        residual is always integrated with `steps`, so this changes how fast Newton
        converges, never where, and the derivatives of the solution (J, C,
        `jax.grad`) stay exact: the implicit function theorem uses the exact Jacobian
        at the root. Large vmapped batches with a coarse slope can hang XLA's
        multi-threaded CPU runtime on some hosts (see the documentation's FAQ for the
        workaround).
    - `jacobian_solver`: the fixed-step solver of that coarser integration; default
        `None`, `ode_solver`. A cheaper one (say Tsit5 when `ode_solver` is of higher
        order) makes Newton's slope cheaper still; the root and its derivatives are
        unchanged.
    - `retry_exact`: when Newton's slope is approximate (`jacobian_steps`,
        `jacobian_solver`, or a root finder other than `optimistix.Newton`, such as
        `optimistix.Chord`) and the root find fails, retry it once from the same
        initial guess by Newton on the exact slope (same tolerances); `num_steps` then
        counts both. Default `True`. Vmapped, the retry runs only while a lane of the
        batch needs it (the lanes that converged keep their root).
    - `stability`: `None` (the default): the equilibrium is returned unchecked.
        `cf.ConjugatePointTest()`: every solve also checks the equilibrium's elastic
        stability and returns `RESULTS.unstable` where it fails (past a buckling load:
        a straight rod under a compressive tip force beyond Euler's load π²EI/4L²); one more
        forward pass with nine tangents (the base orientation and wrench).

    The defaults favour compile time (a Monte Carlo compiles once and runs wide
    batches). A real-time loop that compiles once and then runs one step at a time
    is faster with the unrolled stages, fewer steps and a coarse slope, e.g.
    `SpatialSolver(ode_solver=cf.UnrolledRungeKutta(), steps=16, jacobian_steps=3)`
    (the derivatives stay exact), in a process set up by `cf.configure_realtime_cpu`.
    """

    ode_solver: dfx.AbstractSolver = LoopedRungeKutta()
    steps: int = eqx.field(static=True, default=24)
    min_piece_steps: int = eqx.field(static=True, default=3)
    root_finder: optx.AbstractRootFinder = optx.Newton(rtol=1e-10, atol=1e-10)
    max_newton_steps: int = eqx.field(static=True, default=30)
    kink_iterations: int = eqx.field(static=True, default=3)
    jacobian_steps: int | None = eqx.field(static=True, default=None)
    jacobian_solver: dfx.AbstractSolver | None = None
    retry_exact: bool = eqx.field(static=True, default=True)
    stability: ConjugatePointTest | None = None

    def __check_init__(self):
        if self.stability is not None and not isinstance(self.stability, ConjugatePointTest):
            raise ValueError(f"SpatialSolver: stability must be None or contforce.ConjugatePointTest(), "
                             f"got {self.stability!r}")
        for name in ("steps", "min_piece_steps", "max_newton_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"SpatialSolver: {name} must be >= 1")
        if self.jacobian_steps is not None and self.jacobian_steps < 1:
            raise ValueError("SpatialSolver: jacobian_steps must be >= 1 or None")
        if self.kink_iterations < 0:
            raise ValueError("SpatialSolver: kink_iterations must be >= 0")
        if not isinstance(self.retry_exact, bool):
            raise ValueError(f"SpatialSolver: retry_exact must be True or False, got {self.retry_exact!r}")
        for name, value, optional in (("ode_solver", self.ode_solver, False),
                                      ("jacobian_solver", self.jacobian_solver, True)):
            if not (isinstance(value, dfx.AbstractSolver) or (optional and value is None)):
                raise ValueError(f"SpatialSolver: {name} must be a diffrax solver (such as "
                                 f"contforce.UnrolledRungeKutta()), got {value!r}")


def approximate_slope(solver: SpatialSolver) -> bool:
    """Whether Newton's slope is approximate (a coarser or other integration, or a
    root finder other than `optimistix.Newton`)."""
    return (solver.jacobian_steps is not None or solver.jacobian_solver is not None
            or not isinstance(solver.root_finder, optx.Newton))


def exact_newton(solver: SpatialSolver) -> optx.Newton:
    """Newton with the root finder's tolerances (the retry's root finder)."""
    finder = solver.root_finder
    return optx.Newton(rtol=getattr(finder, "rtol", 1e-10), atol=getattr(finder, "atol", 1e-10))
