"""The on-disk layout of a sweep, and how it is kept safe across interruptions.

    DIR/config.toml      the config text as given (or the built-in default)
    DIR/config.json      the resolved config: every case expanded, every key filled in
    DIR/results.zarr     per-trial, per-step results (Zarr v2; `xarray.open_zarr`)
    DIR/.progress/       one marker file per finished chunk of trials
    DIR/summary.csv      one row per configuration (written last)
    DIR/plots/           force error vs step per configuration, and an overview

Safety: a chunk's marker is written (atomically, by rename) only after its results
are in the store, so a chunk without a marker is simply computed again; each chunk
of trials is exactly one Zarr chunk per variable, so rewriting it never reads a
half-written file. The store is created under a temporary name and renamed into
place, and it records the config's fingerprint, so a different config pointed at
the same DIR is refused.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from ... import ConfigError, atomic_write
from ._config import SweepConfig

STORE = "results.zarr"
PROGRESS = ".progress"


class SweepStore:
    """The results store of one sweep in DIR (see the module docstring)."""

    def __init__(self, out: Path, config: SweepConfig, steps: list[int], F_true: list[np.ndarray],
                 load_names: tuple[str, ...]):
        self.out = Path(out)
        self.config = config
        self.steps = steps
        self.F_true = F_true
        self.load_names = tuple(load_names)
        self.fingerprint = config.fingerprint()
        self.num_trials = config.sweep["trials"]
        self.chunk = config.sweep["chunk_trials"]
        self.num_chunks = -(-self.num_trials // self.chunk)

    # -- opening -------------------------------------------------------------------------

    def check_compatible(self) -> bool:
        """Whether DIR already holds this sweep (resume). Raises `ConfigError` if DIR
        holds a different one or is not a sweep folder; touches nothing."""
        if self.out.exists() and not self.out.is_dir():
            raise ConfigError(f"--out {str(self.out)!r} exists and is not a directory")
        store = self.out / STORE
        if not store.exists():
            return False
        try:
            attrs = json.loads((store / ".zattrs").read_text())
        except (OSError, ValueError):
            raise ConfigError(f"{str(store)!r} exists but is not a contforce sweep store; use another --out") from None
        if attrs.get("contforce_fingerprint") != self.fingerprint:
            raise ConfigError(
                f"--out {str(self.out)!r} holds a sweep with a different config; "
                "use another --out (or the same config and --trials/--seed) to resume"
            )
        return True

    def create_or_open(self) -> None:
        resuming = self.check_compatible()
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / PROGRESS).mkdir(exist_ok=True)
        if not resuming:
            self._create()
        atomic_write(self.out / "config.toml", self.config.source)
        atomic_write(self.out / "config.json", json.dumps(
            {"fingerprint": self.fingerprint, **self.config.resolved()}, indent=2) + "\n")

    def _create(self) -> None:
        import xarray as xr
        import zarr

        # one partial store per process, renamed into place: of several parts that start
        # at once (a job array), one rename wins and the others open its store
        partial = self.out / f".{STORE}.partial-{os.getpid()}"
        shutil.rmtree(partial, ignore_errors=True)
        cases = self.config.cases
        C, N, T = len(cases), self.num_trials, max(self.steps)
        per_config = {}
        for key in cases[0].params:
            values = [c.params[key] for c in cases]
            if any(v is None for v in values):  # a key this configuration's filter does not use
                values = [np.nan if v is None else float(v) for v in values]
            per_config[key] = ("config", np.asarray(values))
        F_true = np.full((C, T, len(self.load_names)), np.nan)
        for i, f in enumerate(self.F_true):
            F_true[i, : len(f)] = f
        ds = xr.Dataset(
            data_vars=dict(
                F_true=(("config", "step", "component"), F_true, {"units": "N", "long_name": "true tip force"}),
                steps=("config", np.asarray(self.steps), {"long_name": "steps of this configuration's scenario"}),
            ),
            coords=dict(
                config=np.asarray([c.name for c in cases]),
                trial=np.arange(N),
                step=np.arange(T),
                component=np.asarray(self.load_names),
                component2=np.asarray(self.load_names),
                **per_config,
            ),
            attrs=dict(
                contforce_fingerprint=self.fingerprint,
                seed=self.config.sweep["seed"],
                description="contforce Monte Carlo sweep: per-trial, per-step force estimates (SI units). "
                "Steps beyond a configuration's `steps` are NaN.",
            ),
        )
        ds.to_zarr(partial, mode="w", consolidated=False, zarr_format=2)
        group = zarr.open_group(partial, mode="a", zarr_format=2)
        specs = {
            "F_est": (("config", "trial", "step", "component"), "f8", np.nan,
                      {"units": "N", "long_name": "force estimate"}),
            "F_cov": (("config", "trial", "step", "component", "component2"), "f8", np.nan,
                      {"units": "N^2", "long_name": "reported force covariance"}),
            "ok": (("config", "trial", "step"), "bool", None,
                   {"long_name": "the model solves behind this step succeeded"}),
        }
        for name, (dims, dtype, fill, attrs) in specs.items():
            d = len(self.load_names)
            shape = tuple({"config": C, "trial": N, "step": T, "component": d, "component2": d}[k] for k in dims)
            chunks = (1, self.chunk, *shape[2:])
            arr = group.create_array(name, shape=shape, chunks=chunks, dtype=dtype, fill_value=fill)
            arr.attrs.update({"_ARRAY_DIMENSIONS": list(dims), **attrs})
        zarr.consolidate_metadata(partial, zarr_format=2)
        try:
            os.replace(partial, self.out / STORE)
        except OSError:  # another part created it first
            shutil.rmtree(partial, ignore_errors=True)
            if not self.check_compatible():
                raise

    # -- chunks ----------------------------------------------------------------------------

    def chunk_range(self, k: int) -> tuple[int, int]:
        return k * self.chunk, min((k + 1) * self.chunk, self.num_trials)

    def _marker(self, c: int, k: int) -> Path:
        return self.out / PROGRESS / f"config{c:04d}-chunk{k:06d}.done"

    def is_done(self, c: int, k: int) -> bool:
        return self._marker(c, k).exists()

    def write_chunk(self, c: int, k: int, F_est, F_cov, ok) -> None:
        """Write trials of chunk k of configuration c (arrays over those trials and the
        configuration's steps), then mark it done."""
        import zarr

        t0, t1 = self.chunk_range(k)
        T = max(self.steps)
        n, steps = t1 - t0, F_est.shape[1]
        pad = lambda a, fill: np.concatenate(
            [a, np.full((n, T - steps, *a.shape[2:]), fill, dtype=a.dtype)], axis=1)
        group = zarr.open_group(self.out / STORE, mode="r+", zarr_format=2)
        group["F_est"][c, t0:t1] = pad(np.asarray(F_est), np.nan)
        group["F_cov"][c, t0:t1] = pad(np.asarray(F_cov), np.nan)
        group["ok"][c, t0:t1] = pad(np.asarray(ok), False)
        atomic_write(self._marker(c, k), json.dumps({"trials": [t0, t1]}) + "\n")

    def read(self, c: int, t0: int, t1: int):
        """F_est, F_cov, ok of trials [t0, t1) of configuration c, over its steps."""
        import zarr

        group = zarr.open_group(self.out / STORE, mode="r", zarr_format=2)
        T = self.steps[c]
        return (group["F_est"][c, t0:t1, :T], group["F_cov"][c, t0:t1, :T], group["ok"][c, t0:t1, :T])
