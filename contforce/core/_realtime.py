"""Process set-up for a real-time loop on the CPU: single calls, one at a time."""

import os

# XLA's CPU runtime runs a program thunk by thunk (a Runge--Kutta stage of the spatial
# rod is about twenty), except a while loop whose body's estimated memory traffic is
# under this backend option (default 1 KiB): that loop is compiled into one kernel.
# Raised, every loop of a single call qualifies (the rod's integrations, the chord's
# iterations, the tangent pass), which speeds up single calls. A vmapped batch is
# slower in one kernel (its loops lose XLA's threads), which is why this is a choice
# for the process, never a default.
_HOIST_KEY = "xla_cpu_small_while_loop_byte_threshold"
_HOIST_VALUE = "1000000000"


def with_hoisted_loops(xla_flags: str) -> str:
    """`xla_flags` (an `XLA_FLAGS` value) with the loop-hoisting backend option added to
    its `--xla_backend_extra_options` (created if absent). A value the flags already
    give that option is kept: the user's setting wins."""
    tokens = xla_flags.split()
    prefix = "--xla_backend_extra_options="
    for i, token in enumerate(tokens):
        if token.startswith(prefix):
            entries = [e for e in token[len(prefix):].split(",") if e]
            if any(e.partition("=")[0] == _HOIST_KEY for e in entries):
                return xla_flags
            tokens[i] = prefix + ",".join([*entries, f"{_HOIST_KEY}={_HOIST_VALUE}"])
            return " ".join(tokens)
    return " ".join([*tokens, f"{prefix}{_HOIST_KEY}={_HOIST_VALUE}"])


def backend_started() -> bool:
    """Whether JAX's backend has started in this process (a computation has run).

    JAX has no public query for this; the answer comes from its internal
    `xla_bridge.backends_are_initialized`, guarded: should a JAX release move or
    rename it, this says True (the conservative answer: `configure_realtime_cpu`
    then refuses rather than silently having no effect)."""
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):
        return True


def configure_realtime_cpu(cores: int | None = 1, *, hoist_loops: bool = True) -> None:
    """Set this process up for single, one-at-a-time calls on the CPU (a real-time
    estimation loop), before JAX's backend starts.

    - `cores`: restrict the process to its first `cores` allowed CPUs (None: leave the
      affinity alone). XLA sizes its CPU thread pool by the affinity when its backend
      starts, and for one point coordinating a larger pool costs more than the work.
    - `hoist_loops`: compile each while loop (the rod's integrations, Newton's and the
      chord's iterations) into one kernel instead of running it kernel by kernel
      (through `XLA_FLAGS`; a value already set there is kept).

    The benchmarks measure it (the spatial robot's single linearisation). Batched
    (vmapped) work is slower in such a process,
    on fewer cores and in one-kernel loops: keep Monte Carlo sweeps in another process.

    Call it first, before any JAX computation (importing `jax` and `contforce` is
    fine). Raises `RuntimeError` if JAX's backend has already started (the settings
    would not take effect) and `ValueError` for a `cores` this process cannot use.
    """
    if cores is not None and (isinstance(cores, bool) or not isinstance(cores, int) or cores < 1):
        raise ValueError(f"configure_realtime_cpu: cores must be a positive int or None, got {cores!r}")
    if not isinstance(hoist_loops, bool):
        raise ValueError(f"configure_realtime_cpu: hoist_loops must be a bool, got {hoist_loops!r}")
    if cores is not None and not hasattr(os, "sched_setaffinity"):
        raise ValueError("configure_realtime_cpu: this platform cannot restrict a process's CPUs; "
                         "pass cores=None")
    allowed = sorted(os.sched_getaffinity(0)) if cores is not None else []
    if cores is not None and cores > len(allowed):
        raise ValueError(f"configure_realtime_cpu: cores={cores}, but this process may use only "
                         f"{len(allowed)} CPUs")
    if backend_started():
        raise RuntimeError("configure_realtime_cpu: JAX's backend has already started (a computation "
                           "has run); call it first thing, before any JAX computation")
    if cores is not None:
        os.sched_setaffinity(0, allowed[:cores])
    if hoist_loops:
        os.environ["XLA_FLAGS"] = with_hoisted_loops(os.environ.get("XLA_FLAGS", ""))
