"""Test-suite set-up: fast by construction.

- **A persistent compilation cache, kept between runs and checkouts.** Compiling is
  over half of the suite's CPU time, and most of it is the same programs every run:
  the cache lives in the user's cache directory, `$XDG_CACHE_HOME/contforce/
  test-compilation-cache` (default `~/.cache/...`; beyond 2 GB JAX itself evicts the
  least recently used entries), shared by every checkout on the machine: a fresh clone,
  a worktree or a `git clean -fdx` loads what an earlier run compiled, and only the
  first run on a machine (or after a JAX upgrade) compiles everything. A program's
  cache key is its whole HLO, the JAX and XLA versions and the compile options: an
  edited function compiles again, nothing stale is ever loaded. If that directory
  cannot be created, the checkout's `.pytest_cache/jax-compilation-cache` is used;
  `JAX_COMPILATION_CACHE_DIR`, if set, is used instead of either (an empty directory
  makes a cold run). It is set in the environment before JAX is imported, so the test
  process, its pytest-xdist workers, the few `contforce` subprocesses and the notebook
  kernels all share it: a program compiled by one of them is loaded, not compiled
  again, by the others.
- **Four CPU devices** (`jax_num_cpu_devices`, also in the environment), so that
  sharding over several devices is tested in-process; everything else runs on device
  0. The subprocesses and kernels get the same four devices, because the device count
  is part of a compiled program's cache key: with it they load what the tests compiled.
- **The notebooks first** (see `pytest_collection_modifyitems`).
- **In-process command line.** `run_cli([...])` runs `contforce.apps.cli.main` and returns
  `(status, stdout, stderr)`; only a few end-to-end tests start real subprocesses.
"""

import os
import sys

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _default_cache_dir():
    """The user's cache directory (every checkout shares it), else the checkout's."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    path = os.path.join(base, "contforce", "test-compilation-cache")
    try:
        os.makedirs(path, exist_ok=True)
        if os.access(path, os.W_OK):
            return path
    except OSError:
        pass
    return os.path.join(_ROOT, ".pytest_cache", "jax-compilation-cache")


if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _default_cache_dir()
os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(2 * 1024**3))  # bytes; LRU beyond
# Cache every program (the default keeps only those over 1 s): a cold run compiles about
# 1300 programs of under 0.2 s (eager operations, each shape once per process), 70 s of
# the workers' time, which every later run would compile again.
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
NUM_DEVICES = 4
os.environ["JAX_NUM_CPU_DEVICES"] = str(NUM_DEVICES)

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_compilation_cache_max_size", int(os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"]))
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
jax.config.update("jax_num_cpu_devices", NUM_DEVICES)
# Implicit rank promotion (broadcasting arrays of different ranks) and implicit dtype
# promotion are errors, as in diffrax's tests: every broadcast and every mix of dtypes
# in contforce is explicit (Python scalars stay weakly typed). jaxlie's SO(3) maths,
# which mixes integer and float arrays, runs inside `cf.core.standard_promotion()`.
jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "strict")

sys.path.insert(0, os.path.dirname(__file__))

import pytest  # noqa: E402


@pytest.fixture
def run_cli(capsys):
    """Run the command line in this process: `run_cli("sweep", cfg, "--out", d)` returns
    `(status, stdout, stderr)`, exactly what the console script would print."""
    from contforce.apps.cli import main

    def run(*args):
        capsys.readouterr()  # drop anything printed before
        status = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return status, out, err

    return run


@pytest.fixture(scope="session")
def subprocess_env():
    """The environment of the end-to-end subprocesses: this checkout on the path and
    the run's compilation cache."""
    return dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def pytest_collection_modifyitems(config, items):
    """The notebooks first. pytest-xdist (`--dist loadgroup`) hands out the grouped
    files first (most tests first), then the single tests in collection order; the
    notebooks, the longest single tests (30-90 s each), would otherwise come last and
    leave one worker running them alone at the end."""
    items.sort(key=lambda item: item.path.name != "test_notebooks.py")
