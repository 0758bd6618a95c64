"""The console script: one real subprocess as a user would run it, the rest in-process
through `contforce.apps.cli.main` (the same code path, without a new interpreter)."""

import shutil
import subprocess
import sys
import pytest

pytestmark = pytest.mark.xdist_group("cli")  # one worker: the tests share compilations


def _contforce():
    exe = shutil.which("contforce")
    return [exe] if exe else [sys.executable, "-m", "contforce.apps.cli"]


def test_default_model_prints_the_paper_values(subprocess_env):
    """End to end: the installed console script (or `python -m contforce.apps.cli`)."""
    out = subprocess.run(_contforce(), capture_output=True, text=True, env=subprocess_env,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert "215.324" in out.stdout and "98.939" in out.stdout and "0.687777" in out.stdout
    assert "1.094" in out.stdout and "0.003988" in out.stdout


def test_loaded_model_and_bad_input(run_cli):
    status, out, err = run_cli("model", "--force-mN", "30", "30")
    assert status == 0, err
    assert "tip pose" in out and "F = [30. 30.] mN" in out and "elastically stable" in out
    assert "compiling" in err and "solved in" in err  # what it is doing, on stderr
    status, out, err = run_cli("model", "--tau-mNm", "0", "0", "--force-mN", "-180", "0")  # just past Euler's load
    assert status == 1 and "tip pose" not in out and "elastically unstable" in err
    status, out, err = run_cli("model", "--force-mN", "-20000", "0")  # far past buckling: the solve fails
    assert status == 1 and "tip pose" not in out
    assert err.splitlines()[-1].startswith("contforce: a non-finite value") and "contforce: contforce" not in err
    status, _, err = run_cli("model", "--length", "-1")
    assert status == 2
    assert "length" in err and err.count("\n") == 1
    status, _, err = run_cli("model", "--tau-mNm", "1", "2", "3")
    assert status == 2 and "--tau-mNm" in err
    status, _, err = run_cli("model", "--tau", "12", "6")  # the former name, without its unit
    assert status == 2 and "--tau is now --tau-mNm" in err


def test_the_compilation_cache_directory(monkeypatch, tmp_path):
    """The commands keep compiled programs in the user's cache directory unless told
    otherwise (a cache JAX already has is left alone: the tests' own, here)."""
    import jax

    from contforce.apps.cli import compilation_cache_dir, use_compilation_cache

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("CONTFORCE_COMPILATION_CACHE", raising=False)
    assert compilation_cache_dir() == str(tmp_path / "contforce" / "jax")
    monkeypatch.setenv("CONTFORCE_COMPILATION_CACHE", "0")
    assert compilation_cache_dir() is None
    monkeypatch.setenv("CONTFORCE_COMPILATION_CACHE", str(tmp_path / "mine"))
    assert compilation_cache_dir() == str(tmp_path / "mine")
    before = jax.config.jax_compilation_cache_dir
    use_compilation_cache()
    assert jax.config.jax_compilation_cache_dir == before and before


def test_a_kept_program_gives_the_same_numbers_without_tracing(monkeypatch, tmp_path):
    """`cached_call` (what `contforce model` runs through): the first call exports the
    traced program beside the compilation cache, a later one deserialises and calls it
    without tracing the function; another structure gets its own program, a leaf known
    only by its address or a turned-off cache calls the function directly."""
    import jax.numpy as jnp
    import numpy as np

    import contforce as cf
    from contforce.apps import _exported
    from contforce.apps._exported import cached_call

    kept = _exported.directory
    monkeypatch.setattr(_exported, "directory", lambda: kept() and tmp_path / "exported")
    monkeypatch.delenv("CONTFORCE_COMPILATION_CACHE", raising=False)
    traced = []

    def fn(model, F):
        traced.append(1)
        return model.p0 + model.C @ F, jnp.sum(F)

    r = np.random.default_rng(0)
    model = cf.LinearForceModel(jnp.asarray(r.normal(size=3)), jnp.asarray(r.normal(size=(3, 2))),
                                jnp.asarray(r.normal(size=(3, 2))))
    F = jnp.asarray([0.3, -0.2])
    first = cached_call("t", fn, model, F)
    assert len(traced) == 1 and len(list((tmp_path / "exported").iterdir())) == 1
    again = cached_call("t", fn, model, F * 2)
    assert len(traced) == 1  # loaded, not traced
    np.testing.assert_allclose(again[0], model.p0 + model.C @ (F * 2), rtol=1e-15)
    np.testing.assert_allclose(first[1], 0.1, rtol=1e-15)
    cached_call("t", fn, model, jnp.zeros(3)[:2].reshape(1, 2)[0])  # same shapes: same program
    assert len(traced) == 1
    wide = cf.LinearForceModel(model.p0, model.J, jnp.zeros((3, 3)))
    cached_call("t", fn, wide, jnp.ones(3))
    assert len(traced) == 2 and len(list((tmp_path / "exported").iterdir())) == 2

    class Unnamed:  # a static leaf known only by its address: no key, a direct call
        pass

    cached_call("t", lambda m, F, _: fn(m, F), model, F, Unnamed())
    assert len(traced) == 3 and len(list((tmp_path / "exported").iterdir())) == 2
    monkeypatch.setenv("CONTFORCE_COMPILATION_CACHE", "0")
    cached_call("t", fn, model, F)
    assert len(traced) == 4
