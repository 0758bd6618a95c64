"""The console script, run as a user would, in a subprocess."""

import os
import shutil
import subprocess
import sys


def _contforce():
    exe = shutil.which("contforce")
    return [exe] if exe else [sys.executable, "-m", "contforce.cli"]


def _run(*args):
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(__file__)))
    return subprocess.run([*_contforce(), *args], capture_output=True, text=True, env=env, timeout=300)


def test_default_model_prints_the_paper_values():
    out = _run()
    assert out.returncode == 0, out.stderr
    assert "215.324" in out.stdout and "98.939" in out.stdout and "0.687777" in out.stdout
    assert "1.094" in out.stdout and "0.003988" in out.stdout


def test_loaded_model_and_bad_input():
    out = _run("model", "--force", "30", "30")
    assert out.returncode == 0, out.stderr
    assert "tip pose" in out.stdout
    bad = _run("model", "--length", "-1")
    assert bad.returncode == 2
    assert "length" in bad.stderr and bad.stderr.count("\n") == 1
    wrong = _run("model", "--tau", "1", "2", "3")
    assert wrong.returncode == 2 and "--tau" in wrong.stderr
