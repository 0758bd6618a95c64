"""Single-step latency of the filters, as a real-time loop would call them.

One measurement at a time: the jitted `filter.step` is called on the paper's test-1
measurements (one trial, seed 0), the force estimate fed back each step, and every
call timed to its result (`jax.block_until_ready`). This is the 5 kHz real-time case:
batch size 1, nothing to overlap with.

JAX's CPU client runs each call on a worker thread by default ("async dispatch"), so
that Python can queue more work while it runs. A real-time loop has no more work to
queue; it waits for every result, and the hand-off to the worker thread and back costs
more than the step itself on a busy 2-core machine. The flag that runs calls inline,
`jax_cpu_enable_async_dispatch`, is read once, when JAX's CPU backend starts, so each
setting is measured in its own process.

XLA's CPU runtime also runs the kernels of one call on a pool of threads sized, when
the backend starts, by the CPUs the process may use; for a batch of one, coordinating
that pool costs more than the arithmetic of a large program (the spatial rod: README,
"One core for one call"). A real-time loop pins its process to one core before JAX
starts (`taskset -c 0 python ...`, or `os.sched_setaffinity(0, {0})` first thing, as
`--dispatch pinned` does here with `use_cores`). `--dispatch realtime` adds the rest of
`cf.configure_realtime_cpu(1)`: each while loop (the rod's integration, Newton's
iterations) compiled into one kernel instead of run kernel by kernel.

Run:  python benchmarks/bench_latency.py [--dispatch all|async|sync|pinned|realtime] [--repeats 20]
"""

import argparse
import os
import subprocess
import sys
import time


def use_cores(cores: int | None, hoist_loops: bool = False) -> None:
    """Restrict this process to its first `cores` CPUs (None: leave it alone) and, with
    `hoist_loops`, compile each while loop into one kernel: `cf.configure_realtime_cpu`.
    XLA reads both when its backend starts, so this must run before the first JAX
    computation; it raises if that has already run."""
    if cores is None and not hoist_loops:
        return
    from contforce import configure_realtime_cpu

    try:
        configure_realtime_cpu(cores, hoist_loops=hoist_loops)
    except ValueError as e:  # a bad --cores: a command-line error
        raise SystemExit(f"--cores: {e}") from None


def step_times(filt, model, zs, repeats: int):
    """Seconds of each call of the jitted `filt.step`, one measurement at a time, the
    state fed back, over `repeats` runs through `zs` (after one compiling call), and
    the last step's output."""
    import jax

    step = jax.jit(lambda state, z: filt.step(model, state, z))
    jax.block_until_ready(step(filt.init(model, zs[0]), zs[0]))  # compile
    times = []
    for _ in range(repeats):
        state = filt.init(model, zs[0])
        for z in zs:
            t = time.perf_counter()
            state, out = step(state, z)
            jax.block_until_ready(out)
            times.append(time.perf_counter() - t)
    return times, out


def measure(dispatch: str, repeats: int) -> None:
    import jax

    if dispatch in ("sync", "pinned", "realtime"):
        # Before the first computation: the CPU backend reads it when it starts.
        jax.config.update("jax_cpu_enable_async_dispatch", False)
    if dispatch in ("pinned", "realtime"):
        use_cores(1, hoist_loops=dispatch == "realtime")
    import jax.numpy as jnp
    import numpy as np

    import contforce as cf

    robot = cf.PlanarTendonRobot()
    Q = jnp.diag(jnp.array([1e-6, 1e-6, np.radians(1.0) ** 2, 1e-6, 1e-6]))
    Sigma_F = jnp.eye(2) * 1e-4
    W_tau, W_F = jnp.eye(2) * (0.5e-3) ** 2, jnp.eye(2) * (2e-3) ** 2
    scenario = cf.paper_test1()
    z_true, _ = cf.true_measurements(robot, scenario)
    zs = cf.simulate_measurements(jax.random.key(0), z_true, Q)
    filters = {
        "paper EKF": cf.PaperEKF(Q, Sigma_F),
        "recursive EKF": cf.RecursiveEKF(Q, W_tau, W_F),
        "recursive EKF, jump test (M = 30)": cf.RecursiveEKF(Q, W_tau, 0 * W_F, jump_window=30),
        "iterated EKF (3 iterations)": cf.IteratedEKF(Q, W_tau, W_F),
        "UKF": cf.UnscentedKF(Q, W_tau, W_F),
    }
    print(f"dispatch: {dispatch} (jax_cpu_enable_async_dispatch={dispatch == 'async'}, "
          f"CPUs {sorted(os.sched_getaffinity(0))}), device: {jax.devices()[0].device_kind}, jax {jax.__version__}")
    print("| filter | median µs | 90th percentile µs | 99th percentile µs |")
    print("|---|---|---|---|")
    for name, filt in filters.items():
        times, out = step_times(filt, robot, zs, repeats)
        if not bool(out.ok):
            raise RuntimeError(f"{name}: a model solve failed in the timed run")
        us = np.asarray(times) * 1e6
        print(f"| {name} | {np.median(us):.0f} | {np.percentile(us, 90):.0f} | "
              f"{np.percentile(us, 99):.0f} |", flush=True)

    # The checked public function, for comparison: its input checks run in Python.
    F_prev = jnp.zeros(2)
    cf.paper_ekf_update(robot, zs[0], F_prev, Q, Sigma_F)
    times = []
    for z in zs:
        t = time.perf_counter()
        mean, cov = cf.paper_ekf_update(robot, z, F_prev, Q, Sigma_F)
        jax.block_until_ready(cov)
        times.append(time.perf_counter() - t)
        F_prev = mean[5:]
    print(f"| cf.paper_ekf_update (input checks in Python) | {np.median(times) * 1e6:.0f} | "
          f"{np.percentile(times, 90) * 1e6:.0f} | {np.percentile(times, 99) * 1e6:.0f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dispatch", choices=["all", "async", "sync", "pinned", "realtime"], default="all",
                        help="pinned: sync, the process on one core")
    parser.add_argument("--repeats", type=int, default=20, help="runs over the 100 steps")
    args = parser.parse_args()
    if args.dispatch != "all":
        measure(args.dispatch, args.repeats)
        return
    for dispatch in ("async", "sync", "pinned", "realtime"):
        subprocess.run(
            [sys.executable, __file__, "--dispatch", dispatch, "--repeats", str(args.repeats)],
            check=True,
        )
        print()


if __name__ == "__main__":
    main()
