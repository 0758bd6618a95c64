r"""Running a sweep: chunks of trials, sharded over every JAX device, resumable.

Determinism. Trial i of every configuration draws its noise from
`fold_in(PRNGKey(seed), i)` (common random numbers across configurations). Trials
are computed in compiled calls of a fixed `device_batch` trials per device, whatever
`chunk_trials` and the number of devices, so every trial's numbers are the same bits
in any run; the summary is reduced from the stored per-trial results in fixed blocks
of trials, so `summary.csv` is byte-identical across chunk sizes and device counts.

Multi-device. The trial axis of each call is sharded over a 1-D `jax.sharding.Mesh`
of all devices (`jax.devices()`), so one command uses every GPU of a machine.

Multi-process. After `jax.distributed.initialize()` (`contforce sweep --distributed`,
see `initialize_distributed`), `jax.devices()` spans every process's devices and the
same mesh shards each call's trials over all of them: every process computes its own
shard, and the results are gathered (`process_allgather`) to process 0, the one writer
of DIR. Process 0 alone checks and opens the store, decides which chunks are still to
do and broadcasts that list, so the other processes need neither DIR nor a shared
filesystem; they print nothing and return no rows. The bits are those of a
one-process run (the calls are the same `device_batch` trials per device).
"""

from __future__ import annotations

import csv
import functools
import io
import sys
import time
from pathlib import Path

import numpy as np

from ... import ConfigError, atomic_write, build_filter, sensor_covariance, treated_filter, uncertain_models
from ...filters._entry import load_correlation
from ._config import SweepConfig, build_robot, case_scenario
from ._progress import Heartbeat, ProgressLines
from ._store import STORE, SweepStore

#: Trials per block when reducing the stored results to the summary (fixed, so the
#: summary does not depend on chunk size).
SUMMARY_BLOCK = 4096

SUMMARY_METRICS = (
    "final_force_rmse_mN",
    "final_force_crlb_mN",
    "rmse_to_crlb",
    "mean_force_rmse_mN",
    "final_nees",
    "nees_lower_95",
    "nees_upper_95",
    "fraction_steps_nees_in_bounds",
    "final_coverage_1sigma",
    "final_coverage_3sigma",
    "median_time_to_converge",
    "fraction_converged",
    "solver_failures",
)


@functools.cache
def _compiled_measurements():
    """The noise-free measurements of a scenario, compiled once per process."""
    import equinox as eqx

    from contforce.simulation import true_measurements

    return eqx.filter_jit(true_measurements)


class Prepared:
    """What the work needs for each configuration, built (and validated) up front.
    `bounds=False` skips each configuration's Cramér–Rao bound (`crlb` is then None):
    only the process that writes the summary needs it. With `[uncertainty]` the truth
    is simulated at the parameters' truth, each case's filter runs on the model its
    `parameters` key names, and the bound is the one with the parameters unknown under
    their prior, at their truth, over the whole scenario (`cf.calibration.force_crlb`
    of its trajectory). A load whose strategy correlates its prior (a distributed
    load, partly unobserved by any sensor) has the Bayesian bound with the filter's
    prior `P_F0`."""

    def __init__(self, config: SweepConfig, *, bounds: bool = True):
        import jax.numpy as jnp

        from contforce.analysis import scenario_force_crlb

        measure = _compiled_measurements()

        self.config = config
        self.robot = build_robot(config)
        models = uncertain_models(self.robot, config.uncertainty)
        self.items = []
        for case in config.cases:
            scenario = case_scenario(config, case, self.robot)
            Q = sensor_covariance(config.robot, case.params, case.sensor_covariance, self.robot)
            average = case.params["average"]
            z_true, ok = measure(models.truth, scenario)
            ok = np.asarray(ok)
            if not ok.all():
                raise ConfigError(f"case {case.name!r}: the model does not solve the scenario at step "
                                  f"{int(np.argmin(ok))} (load too large?)")
            F = np.asarray(scenario.F)
            changes = np.nonzero(np.any(F[1:] != F[:-1], axis=1))[0]
            static_from = int(changes[-1] + 1) if changes.size else 0
            crlb = None
            treatment = case.params.get("parameters", "nominal")
            filt = build_filter(case.params, Q / average, models.nominal, case.Sigma_F)
            if bounds and models.uncertain is None:
                # a load with a correlated prior (a distributed load) is partly unobserved: its bound keeps the prior
                prior = getattr(filt, "P_F0", None) if load_correlation(self.robot) is not None else None
                bound = scenario_force_crlb(self.robot, scenario, jnp.asarray(Q / average), static_from, prior)
                crlb = float(np.sqrt(np.trace(np.asarray(bound))))
            elif bounds:
                crlb = _uncertain_bound(models, scenario, Q / average)
            self.items.append(dict(
                case=case, scenario=scenario, z_true=z_true, Q=Q, average=average,
                filter=treated_filter(filt, case.params, models), model=models.for_treatment(treatment), crlb=crlb,
            ))


def _uncertain_bound(models, scenario, Q) -> float:
    """The RMS bound (N) on the final load with the parameters unknown under their
    prior, at their truth: every run of a constant load an unknown, the parameters
    shared by the whole scenario."""
    from contforce import calibration as cal
    from contforce.core import RESULTS

    model = models.uncertain
    bound = cal.force_crlb(model.setup, model.parameters, np.asarray(scenario.tau), np.asarray(scenario.F), Q,
                           u=models.truth_u)
    if not bool(bound.result == RESULTS.successful):
        raise ConfigError(f"scenario {scenario.name!r}: the bound with uncertain parameters failed")
    return float(np.sqrt(np.trace(np.asarray(bound.unknown))))



def run_sweep(config: SweepConfig, out: str | Path, *, progress: bool | None = None,
              echo=print, devices=None, part: tuple[int, int] | None = None,
              merge: bool = False) -> list[dict]:
    """Run (or resume) the sweep into `out`; returns the summary rows (empty if other
    parts' chunks are still missing).

    `part=(i, n)` (1 ≤ i ≤ n): compute only the chunks of part i of n (chunk j of the
    sweep's list, configuration by configuration, belongs to part j mod n + 1), so n
    independent processes (a job array, no coordinator) fill one store; concurrent
    parts never write the same chunk or marker. The part that finds every chunk done
    when it finishes writes the summary and plots. `merge=True` computes nothing: it
    writes the summary and plots if every chunk is present and raises a `ConfigError`
    naming the missing ones otherwise.

    `devices`: the JAX devices to shard trials over, a sequence of devices or a count
    (the first that many of `jax.devices()`); default all of them. The results do not
    depend on it (see the module docstring).

    Validation happens before anything is written: the config (already parsed), DIR
    (a different sweep there is refused), and every configuration's robot, scenario
    and filter."""
    import jax

    out = Path(out)
    processes = jax.process_count()
    writer = jax.process_index() == 0
    if not writer:
        echo, progress = (lambda *a, **k: None), False
    if merge and processes == 1 and not (out / STORE).exists():  # refuse at once (below: process 0's turn)
        raise ConfigError(f"--merge: {str(out)!r} holds no results of a sweep yet; run its parts (--part I/N) first")
    if processes == 1 and part is None and not merge:
        rows = _finished_summary(out, config)
        if rows is not None:
            echo(f"contforce sweep: {str(out)!r} holds this sweep, finished: its summary")
            echo(format_table(rows))
            return rows
    devices = _devices(devices, processes)
    started = time.perf_counter()
    alive = writer and progress is not False
    if alive:
        print(f"contforce sweep: preparing {len(config.cases)} configuration(s): solving the scenarios and "
              "their bounds (compiling on a first run) ...", file=sys.stderr, flush=True)
    with Heartbeat("preparing the configurations", enabled=alive and not sys.stderr.isatty()):
        prepared = Prepared(config, bounds=writer)
    echo(f"contforce sweep: configurations prepared (scenarios solved, bounds) in "
         f"{time.perf_counter() - started:.1f} s")
    store = SweepStore(out, config, [it["scenario"].num_steps for it in prepared.items],
                       [np.asarray(it["scenario"].F) for it in prepared.items], prepared.robot.load_names)
    every = [(c, k) for c in range(len(prepared.items)) for k in range(store.num_chunks)]
    mine = every if part is None else [ch for j, ch in enumerate(every) if j % part[1] == part[0] - 1]
    todo_mask = _open_store(store, prepared, out, every, mine, merge, writer, processes)
    if merge:
        return _finish(store, prepared, out, echo)
    todo = [ch for ch, left in zip(mine, todo_mask) if left]
    where = f" in {processes} processes" if processes > 1 else ""
    echo(f"contforce sweep: {len(prepared.items)} configuration(s) x {store.num_trials} trials on "
         f"{len(devices)} {devices[0].platform} device(s){where}")
    _run_chunks(config, prepared, store, todo, devices, progress, writer, processes)
    if processes > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("contforce sweep: every chunk written")
    if not writer:
        return []

    missing = [(c, k) for c, k in every if not store.is_done(c, k)]
    if part is not None and missing:
        echo(f"contforce sweep: part {part[0]}/{part[1]} done; {len(missing)} chunk(s) of other parts are "
             "still missing: the last part to finish, or --merge, writes the summary")
        return []
    return _finish(store, prepared, out, echo)


def _finished_summary(out: Path, config: SweepConfig) -> list[dict] | None:
    """The summary rows of DIR if it holds this very sweep, every chunk done and the
    summary written (a rerun of a finished sweep then computes nothing); else None.
    A different sweep in DIR raises the `ConfigError` that refuses it."""
    store = SweepStore(out, config, [], [], ())
    summary = out / "summary.csv"
    if not store.check_compatible() or not summary.exists():
        return None
    if not all(store.is_done(c, k) for c in range(len(config.cases)) for k in range(store.num_chunks)):
        return None
    with open(summary, newline="") as f:
        rows = [{key: _parse_cell(value) for key, value in row.items()} for row in csv.DictReader(f)]
    return rows if len(rows) == len(config.cases) else None


def _parse_cell(text: str):
    if text == "":
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _devices(devices, processes: int) -> list:
    """The devices to shard trials over: all (None), the first `devices` (an int), or
    the given ones."""
    import jax

    available = jax.devices()
    if devices is None:
        return list(available)
    if isinstance(devices, int):
        if processes > 1:
            raise ConfigError(f"--devices cannot be combined with a multi-process run ({processes} "
                              "processes): every process's devices take part")
        if not 1 <= devices <= len(available):
            raise ConfigError(f"--devices must be between 1 and {len(available)} (the JAX devices here), "
                              f"got {devices}")
        return list(available[:devices])
    return list(devices)


def _open_store(store, prepared, out, every, mine, merge: bool, writer: bool, processes: int) -> np.ndarray:
    """Process 0 alone touches DIR: it refuses a different sweep before any work, opens
    the store and finds which of `mine` are left to do; the others learn the outcome
    by broadcast. Returns that mask (raises the refusal's `ConfigError`)."""
    import jax

    refused = None
    todo_mask = np.zeros(len(mine), dtype=bool)
    if writer:
        try:
            if merge and not (out / STORE).exists():
                raise ConfigError(f"--merge: {str(out)!r} holds no results of a sweep yet; run its parts "
                                  "(--part I/N) first")
            store.check_compatible()
            if merge:
                _require_all_done(store, prepared, every)
            else:
                store.create_or_open()
                todo_mask = np.array([not store.is_done(c, k) for c, k in mine], dtype=bool)
        except ConfigError as error:
            refused = error
    if processes > 1:
        from jax.experimental import multihost_utils

        flags = multihost_utils.broadcast_one_to_all(np.concatenate([[refused is not None], todo_mask]))
        if flags[0] and refused is None:
            raise ConfigError(f"process 0 refused the sweep into {str(out)!r} (its error says why); "
                              f"this is process {jax.process_index()} of {processes}")
        todo_mask = np.asarray(flags[1:], dtype=bool)
    if refused is not None:
        raise refused
    return todo_mask


def _run_chunks(config, prepared, store, todo, devices, progress, writer: bool, processes: int) -> None:
    """Compute the chunks `todo`, trials sharded over `devices`, each written to the
    store (by process 0) as soon as it is done, with a progress bar."""
    import jax
    import jax.numpy as jnp
    from jax.sharding import Mesh, NamedSharding, PartitionSpec
    from tqdm.auto import tqdm

    from contforce.simulation import run_trials

    sharding = NamedSharding(Mesh(np.asarray(devices), ("trials",)), PartitionSpec("trials"))
    per_call = config.sweep["device_batch"] * len(devices)
    seed = config.sweep["seed"]
    total = store.num_trials * len(prepared.items)
    done = total - sum(np.subtract(*store.chunk_range(k)[::-1]) for _, k in todo)
    terminal = sys.stderr.isatty()
    show = writer and (progress if progress is not None else True)
    bar = tqdm(total=total, initial=done, unit="trial", disable=not (show and terminal),
               dynamic_ncols=True, desc="sweep")
    lines = ProgressLines(total, done, enabled=show and not terminal)
    compiled = set()  # the (filter type, shape) programs already run once here
    with bar, lines:
        for c, k in todo:
            item = prepared.items[c]
            bar.set_description(item["case"].name)
            lines.describe(item["case"].name)
            t0, t1 = store.chunk_range(k)
            parts = []
            for start in range(t0, t1, per_call):
                key = (type(item["filter"]).__name__, item["z_true"].shape)
                first = key not in compiled
                if first and show:
                    print(f"contforce sweep: compiling the {key[0]} trials of {item['case'].name!r} "
                          "(loaded from the compilation cache if an earlier run compiled them) ...",
                          file=sys.stderr, flush=True)
                began = time.perf_counter()
                idx = jax.device_put(np.arange(start, start + per_call), sharding)
                res = run_trials(item["filter"], item["model"], item["z_true"], jnp.asarray(item["Q"]),
                                 jnp.asarray(float(item["average"])), seed, idx)
                d = prepared.robot.load_dim  # an UncertainModel's load holds its parameters after F
                res = _gather((res.F_mean[..., :d], res.F_cov[..., :d, :d], res.ok), processes)
                if first:
                    compiled.add(key)
                    if show:
                        print(f"contforce sweep: ... ready, and the first {per_call} trials run, in "
                              f"{time.perf_counter() - began:.1f} s", file=sys.stderr, flush=True)
                take = min(per_call, t1 - start)
                parts.append([r[:take] for r in res])
                bar.update(take)
                lines.update(take)
            if writer:
                F_est, F_cov, ok = (np.concatenate(p) for p in zip(*parts))
                store.write_chunk(c, k, F_est, F_cov, ok)


def _gather(arrays, processes: int):
    """Host copies of the (trial-sharded) results: on one process its devices' shards,
    on several every process's shards, gathered to all of them."""
    import jax

    if processes == 1:
        return jax.device_get(arrays)
    from jax.experimental import multihost_utils

    return [np.asarray(a) for a in multihost_utils.process_allgather(arrays, tiled=True)]


def initialize_distributed(coordinator: str | None = None, num_processes: int | None = None,
                           process_id: int | None = None) -> None:
    """Start multi-process JAX for a sweep (`contforce sweep --distributed`), before
    anything else uses JAX. Each of the three is taken from its argument, else from the
    environment (`JAX_COORDINATOR_ADDRESS`, `JAX_NUM_PROCESSES`, `JAX_PROCESS_ID`), else
    left to JAX's cluster detection (SLURM, Open MPI, ...). On the CPU the processes
    exchange results over gloo (JAX's default CPU collectives). Raises a `ConfigError`
    naming what is missing or wrong."""
    import os

    import jax

    def from_env(value, name, kind):
        if value is not None or name not in os.environ:
            return value
        try:
            return kind(os.environ[name])
        except ValueError:
            raise ConfigError(f"--distributed: ${name} must be {kind.__name__}, got {os.environ[name]!r}") from None

    coordinator = from_env(coordinator, "JAX_COORDINATOR_ADDRESS", str)
    num_processes = from_env(num_processes, "JAX_NUM_PROCESSES", int)
    process_id = from_env(process_id, "JAX_PROCESS_ID", int)
    if num_processes is not None and num_processes < 1:
        raise ConfigError(f"--distributed: the number of processes must be at least 1, got {num_processes}")
    if process_id is not None and num_processes is not None and not 0 <= process_id < num_processes:
        raise ConfigError(f"--distributed: the process id must be in 0..{num_processes - 1}, got {process_id}")
    try:
        jax.distributed.initialize(coordinator, num_processes, process_id)
    except (ValueError, RuntimeError) as error:
        raise ConfigError(
            "--distributed: could not start multi-process JAX "
            f"(coordinator {coordinator!r}, {num_processes} processes, process id {process_id}): {error}. "
            "Give --coordinator HOST:PORT, --num-processes N and --process-id I (or $JAX_COORDINATOR_ADDRESS, "
            "$JAX_NUM_PROCESSES, $JAX_PROCESS_ID), or run under SLURM or Open MPI") from None


def _require_all_done(store: SweepStore, prepared: Prepared, every) -> None:
    missing = [(c, k) for c, k in every if not store.is_done(c, k)]
    if missing:
        by_case: dict[int, list[int]] = {}
        for c, k in missing:
            by_case.setdefault(c, []).append(k)
        what = "; ".join(f"{prepared.items[c]['case'].name!r} chunk(s) {', '.join(map(str, ks))}"
                         for c, ks in by_case.items())
        raise ConfigError(f"--merge: {len(missing)} of {len(every)} chunks are missing ({what}); "
                          "run the parts that hold them first")


def _finish(store: SweepStore, prepared: Prepared, out: Path, echo) -> list[dict]:
    """The summary and plots, from the stored results (the same bytes whichever process
    writes them)."""
    rows = summarize_store(store, prepared)
    write_summary(out / "summary.csv", rows)
    from ._plots import plot_sweep

    plot_sweep(store, prepared, rows, out / "plots")
    echo(format_table(rows))
    return rows


def summarize_store(store: SweepStore, prepared: Prepared) -> list[dict]:
    """One summary row per configuration, reduced from the stored results in fixed
    blocks of `SUMMARY_BLOCK` trials by the Monte Carlo's `ErrorStatistics`."""
    from contforce.simulation import ErrorStatistics

    rows = []
    N = store.num_trials
    for c, item in enumerate(prepared.items):
        case = item["case"]
        stats = ErrorStatistics(case.params["converge_threshold_mN"] * 1e-3)
        for b0 in range(0, N, SUMMARY_BLOCK):
            F_est, F_cov, ok = store.read(c, b0, min(b0 + SUMMARY_BLOCK, N))
            stats.add(F_est - store.F_true[c][None], F_cov, ok)
        m = stats.metrics()
        final_rmse = m["final_rmse"] * 1e3
        crlb = item["crlb"] * 1e3
        row = {"name": case.name, "trials": N, "steps": store.steps[c], **case.params,
               "seed": store.config.sweep["seed"]}
        row.update(
            final_force_rmse_mN=final_rmse,
            final_force_crlb_mN=crlb,
            rmse_to_crlb=final_rmse / crlb,
            mean_force_rmse_mN=m["mean_rmse"] * 1e3,
            final_nees=m["final_nees"],
            nees_lower_95=m["nees_bounds"][0],
            nees_upper_95=m["nees_bounds"][1],
            fraction_steps_nees_in_bounds=m["fraction_steps_nees_in_bounds"],
            final_coverage_1sigma=m["final_coverage_1sigma"],
            final_coverage_3sigma=m["final_coverage_3sigma"],
            median_time_to_converge=m["median_time_to_converge"],
            fraction_converged=m["fraction_converged"],
            solver_failures=m["solver_failures"],
        )
        rows.append(row)
    return rows


def _cell(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else str(v)


def write_summary(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    columns = list(rows[0])
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row[k]) for k in columns])
    atomic_write(path, buf.getvalue())


def format_table(rows: list[dict]) -> str:
    head = ("name", "filter", "trials", "final RMSE mN", "CRLB mN", "ratio", "NEES", "3σ cov", "failures")
    body = [(r["name"], r["filter"], str(r["trials"]), f"{r['final_force_rmse_mN']:.2f}",
             f"{r['final_force_crlb_mN']:.2f}", f"{r['rmse_to_crlb']:.2f}", f"{r['final_nees']:.2f}",
             f"{r['final_coverage_3sigma']:.3f}", str(r["solver_failures"])) for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))
    return "\n".join([line(head), line(["-" * w for w in widths]), *(line(b) for b in body)])
