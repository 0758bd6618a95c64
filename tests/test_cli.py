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
    assert "tip pose" in out and "F = [30. 30.] mN" in out
    assert "compiling" in err and "solved in" in err  # what it is doing, on stderr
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
