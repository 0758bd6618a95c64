"""`cf.configure_realtime_cpu`: the process set-up for single calls (its effect on the
latency is measured in benchmarks/, not here)."""

import os

import pytest

import contforce as cf
from contforce.core import with_hoisted_loops

OPTION = "xla_cpu_small_while_loop_byte_threshold=1000000000"


@pytest.mark.parametrize("flags, expected", [
    ("", f"--xla_backend_extra_options={OPTION}"),
    ("--xla_dump_to=/tmp/d", f"--xla_dump_to=/tmp/d --xla_backend_extra_options={OPTION}"),
    ("--xla_backend_extra_options=a=1 --xla_dump_to=/tmp/d",
     f"--xla_backend_extra_options=a=1,{OPTION} --xla_dump_to=/tmp/d"),
    # the user's own value of the option is kept
    ("--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0",
     "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"),
])
def test_the_loop_option_joins_the_xla_flags(flags, expected):
    assert with_hoisted_loops(flags) == expected


def test_configure_realtime_cpu_refuses_bad_input_and_a_started_backend(monkeypatch):
    import jax.numpy as jnp

    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/unchanged")
    affinity = os.sched_getaffinity(0)
    for cores in (0, -1, 1.5, True, "1", len(affinity) + 1):
        with pytest.raises(ValueError, match="cores"):
            cf.configure_realtime_cpu(cores)
    with pytest.raises(ValueError, match="hoist_loops"):
        cf.configure_realtime_cpu(1, hoist_loops=1)
    jnp.zeros(1).block_until_ready()  # the backend has started (as everywhere in the suite)
    with pytest.raises(RuntimeError, match="already started"):
        cf.configure_realtime_cpu(1)
    # nothing was changed by the refused calls
    assert os.sched_getaffinity(0) == affinity
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/unchanged"


def test_backend_probe_answers_and_is_guarded(monkeypatch):
    """`backend_started` says True once a computation has run, and True (refuse rather
    than silently do nothing) should JAX's internal probe ever be missing."""
    import jax.numpy as jnp
    from jax._src import xla_bridge

    from contforce.core import backend_started

    jnp.zeros(1).block_until_ready()
    assert backend_started() is True
    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: False)
    assert backend_started() is False  # the probe's own answer is what it reports
    monkeypatch.delattr(xla_bridge, "backends_are_initialized")
    assert backend_started() is True
