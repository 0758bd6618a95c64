"""`contforce sweep`, run as a user would. Three end-to-end checks start the real
console script in subprocesses (the default sweep, a job array with a part killed
with SIGKILL, two `--distributed` processes); everything else calls
`contforce.apps.cli.main` in-process, which is the same code path without a new
interpreter and a new compilation."""

import csv
import glob
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers import CountLowerings

pytestmark = pytest.mark.xdist_group("sweep")  # one worker: the tests share compilations



def read_summary(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# 100 steps, like the paper's tests: the sweeps below compile the programs of the
# default sweep (the paper robot, 100 steps, 32 trials per device per call).
GRID = """
[sweep]
trials = 8
seed = 3
chunk_trials = 32
device_batch = 32

[scenarios.short]
steps = 100
tau_mNm = [{ kind = "ramp", from = [12.0, 6.0], to = [4.0, 2.0] }]
force_mN = [{ kind = "step", at = 5, value = [20.0, -10.0] }]

[[case]]
name = "grid"
scenario = "short"
filter = "paper"
average = [1, 4]
position_sigma_mm = [0.5, 2.0]
"""


@pytest.mark.slow
def test_grid_config_expands_into_configurations(tmp_path, run_cli):
    """A list-valued key expands into a grid. (In-process, and the first sweep of this
    file: it compiles the programs the default sweep's subprocess below then loads from
    the run's compilation cache: the paper robot, a 100-step scenario, 32 trials per
    call on each of the 4 devices.)"""
    cfg = tmp_path / "grid.toml"
    cfg.write_text(GRID)
    out = tmp_path / "grid"
    status, _, err = run_cli("sweep", cfg, "--out", out)
    assert status == 0, err
    # redirected (not a terminal): what it compiles, and progress lines instead of a bar
    assert "compiling the PaperEKF trials" in err and "ready, and the first" in err
    assert "contforce sweep: 32/32 trials (100 %)" in err
    rows = read_summary(out / "summary.csv")
    # a rerun of the finished sweep prints its summary and computes (compiles) nothing
    summary = (out / "summary.csv").read_bytes()
    with CountLowerings() as c:
        status, again, err = run_cli("sweep", cfg, "--out", out)
    assert status == 0 and c.count == 0, err
    assert "holds this sweep, finished" in again and "grid[average=4,position_sigma_mm=2.0]" in again
    assert (out / "summary.csv").read_bytes() == summary
    assert [r["name"] for r in rows] == [
        "grid[average=1,position_sigma_mm=0.5]", "grid[average=1,position_sigma_mm=2.0]",
        "grid[average=4,position_sigma_mm=0.5]", "grid[average=4,position_sigma_mm=2.0]"]
    assert [(r["average"], r["position_sigma_mm"]) for r in rows] == [
        ("1", "0.5"), ("1", "2.0"), ("4", "0.5"), ("4", "2.0")]
    assert all(r["steps"] == "100" and r["trials"] == "8" for r in rows)
    # a noisier position sensor raises the bound; averaging 4 measurements halves it
    crlb = [float(r["final_force_crlb_mN"]) for r in rows]
    assert crlb[1] > crlb[0] and crlb[3] > crlb[2]
    assert crlb[2] == pytest.approx(crlb[0] / 2, rel=1e-9) and crlb[3] == pytest.approx(crlb[1] / 2, rel=1e-9)
    # One Monte Carlo: the sweep's summary is what cf.monte_carlo gives for the same
    # configuration and seed (the same trial function and metrics, one device here).
    import contforce as cf
    from contforce.apps.commands.sweep import parse_config
    from contforce.apps.commands.sweep import Prepared

    for row, item in zip(rows, Prepared(parse_config(GRID)).items):
        m = cf.monte_carlo(cf.PlanarTendonRobot(), item["scenario"], item["filter"], item["Q"], num_trials=8,
                           seed=3, num_average=item["average"], device_batch=32).metrics
        assert float(row["final_force_rmse_mN"]) == pytest.approx(m["final_rmse"] * 1e3, rel=1e-12)
        assert float(row["final_nees"]) == pytest.approx(m["final_nees"], rel=1e-10)
        assert float(row["mean_force_rmse_mN"]) == pytest.approx(m["mean_rmse"] * 1e3, rel=1e-12)


SPATIAL = """
[robot]
model = "spatial"
length = 0.2
tendons = [{ kind = "straight", offset = [0.008, 0.0] }, { kind = "helical", offset = 0.006, phase_deg = 90, rate = 5.0 },
           { kind = "straight", offset = 0.008, angle_deg = 180, end = 0.1 }, { offset = [0.0, -0.008] }]

[[case]]
name = "s"
scenario = "spatial-test1"
filter = ["paper", "recursive"]
position_sigma_mm = 0.5
average = 4
"""


DISC = """
[robot]
model = "spatial"
sensor = "shape"
load = "point"
load_at = 0.2178
load_direction = [-1.0, 0.0, 0.0]

[[case]]
name = "disc"
scenario = "disc-load"
filter = "window"
shape_sigma_mm = 0.4
average = 10
"""


def test_a_spatial_config_builds_the_robot_sensor_and_filters(run_cli, tmp_path):
    """`[robot] model = "spatial"` (docs/models.md), in-process without a sweep:
    the tendon tables become the routings, the sensor keys the tip-pose covariance of
    docs/models.md (σ: 0.5 mm here, 1°, 0.125 N), the tension random walk
    (30 mN per step) the filters' W_τ; a planar key or a bad tendon is refused."""
    import math

    import contforce as cf
    from contforce.apps import build_filter, sensor_covariance
    from contforce.apps.commands.sweep import parse_config
    from contforce.apps.commands.sweep import build_robot

    config = parse_config(SPATIAL)
    robot = build_robot(config)
    assert isinstance(robot, cf.SpatialTendonRobot) and float(robot.length) == 0.2
    a, b, c, d = robot.tendons
    assert np.allclose(np.asarray(a.routing.offset), [0.008, 0.0]) and a.end is None
    assert [float(x) for x in (b.routing.offset, b.routing.phase, b.routing.rate)] == [0.006, math.pi / 2, 5.0]
    assert np.allclose(np.asarray(c.routing.offset), [-0.008, 0.0], atol=1e-18) and c.end == 0.1
    assert np.allclose(np.asarray(d.routing.offset), [0.0, -0.008])
    paper, recursive = config.cases
    Q = sensor_covariance(config.robot, paper.params, None, robot)
    np.testing.assert_allclose(np.diag(Q), [0.5e-3**2] * 3 + [math.radians(1.0) ** 2] * 3 + [0.125**2] * 4,
                               rtol=1e-15)
    assert np.count_nonzero(Q - np.diag(np.diag(Q))) == 0
    fp, fr = build_filter(paper.params, Q / 4, robot), build_filter(recursive.params, Q / 4, robot)
    assert isinstance(fp, cf.PaperEKF) and np.allclose(np.asarray(fp.Sigma_F), np.eye(3) * 1e-4)
    assert isinstance(fr, cf.RecursiveEKF)
    np.testing.assert_allclose(np.asarray(fr.W_tau), np.eye(4) * 0.03**2, rtol=1e-15)
    np.testing.assert_allclose(np.asarray(fr.Q), Q / 4, rtol=1e-15)

    cfg = tmp_path / "bad.toml"
    # the shape sensor and the disc load: a weight of known direction at disc 9
    disc = parse_config(DISC)
    shape = build_robot(disc)
    assert shape.sensor.name == "shape" and len(shape.sensor_at) == 10 and shape.load_at == pytest.approx(0.2178)
    assert shape.load_dim == 1 and np.allclose(np.asarray(shape.load_direction), [-1.0, 0.0, 0.0])
    (case,) = disc.cases
    Q = sensor_covariance(disc.robot, case.params, None, shape)
    np.testing.assert_allclose(np.diag(Q), [0.4e-3**2] * 30 + [0.125**2] * 4, rtol=1e-15)
    scenario = cf.disc_load(shape)
    assert scenario.tau.shape == (20, 4) and np.allclose(np.asarray(scenario.F), 0.005 * 9.81)
    cfg = tmp_path / "bad-disc.toml"
    cfg.write_text(DISC.replace('sensor = "shape"', 'sensor = "stereo"'))
    status, _, err = run_cli("sweep", cfg, "--out", tmp_path / "o")
    assert status == 2 and "sensor must be one of" in err and err.count("\n") == 1, err
    for bad, key in [(SPATIAL.replace("position_sigma_mm", "angle_sigma_deg"), "angle_sigma_deg"),
                     (SPATIAL.replace('kind = "helical"', 'kind = "spiral"'), "robot.tendons[1].kind"),
                     (SPATIAL.replace("rate = 5.0", "twist = 5.0"), "twist"),
                     (SPATIAL.replace("length = 0.2", "length = -0.2"), "length"),
                     (SPATIAL.replace('"spatial-test1"', '"test1"'), "test1")]:
        cfg.write_text(bad)
        status, _, err = run_cli("sweep", cfg, "--out", tmp_path / "o")
        assert status == 2 and key in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


def test_default_sweep_runs_the_four_paper_cases(tmp_path, run_cli):
    """The README's main job on the built-in default (in-process: the grid test above
    compiled its programs; the console script itself runs in the job-array and
    two-process tests below and in tests/test_cli.py)."""
    out = tmp_path / "paper"
    status, stdout, err = run_cli("sweep", "--out", out, "--trials", 6)
    assert status == 0, err
    rows = read_summary(out / "summary.csv")
    assert [r["name"] for r in rows] == ["fig5", "fig6", "fig7", "fig8"]
    for col in ("name", "trials", "steps", "final_force_rmse_mN", "solver_failures", "final_nees",
                "final_coverage_3sigma", "median_time_to_converge", "average", "filter", "scenario"):
        assert col in rows[0]
    assert [r["average"] for r in rows] == ["1", "10", "1", "100"]
    assert [r["scenario"] for r in rows] == ["test1", "test1", "test2", "test2"]
    assert all(r["trials"] == "6" and r["steps"] == "100" and r["solver_failures"] == "0" for r in rows)
    # the printed table, and the paper's qualitative claim for test 2 (better sensor converges)
    assert "fig8" in stdout and "final RMSE" in stdout
    assert float(rows[3]["final_force_rmse_mN"]) < 0.5 * float(rows[2]["final_force_rmse_mN"])
    # the labelled store opens in one line and agrees with the summary
    import xarray as xr

    ds = xr.open_zarr(out / "results.zarr")
    assert ds.F_est.dims == ("config", "trial", "step", "component")
    err = ds.F_est.sel(config="fig8").values[:, -1] - ds.F_true.sel(config="fig8").values[-1]
    rmse = np.sqrt(np.mean(np.sum(err**2, axis=-1))) * 1e3
    assert rmse == pytest.approx(float(rows[3]["final_force_rmse_mN"]), rel=1e-12)
    assert (out / "config.json").exists() and (out / "config.toml").exists()
    for name in ("fig5", "fig6", "fig7", "fig8"):
        assert (out / "plots" / f"error_{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


BAD_CONFIGS = [
    ("[sweep]\ntrails = 3\n", "trails"),
    ("[sweep]\ntrials = -3\n[[case]]\nname='a'\n", "sweep.trials"),
    ("[sweep]\ntrials = 'many'\n[[case]]\nname='a'\n", "sweep.trials"),
    ("[[case]]\nname='a'\naverage = 0\n", "average"),
    ("[[case]]\nname='a'\nfilter = 'kalman'\n", "filter"),
    ("[[case]]\nname='a'\nposition_sigma_mm = -1.0\n", "position_sigma_mm"),
    ("[[case]]\nname='a'\nSigma_F = [[1.0, 2.0], [2.0, 1.0]]\n", "Sigma_F"),
    ("[[case]]\nname='a'\nsensor_covariance = [[1.0, 0.0], [0.0, 1.0]]\n", "sensor_covariance"),
    ("[robot]\nlength = -0.1\n[[case]]\nname='a'\n", "length"),
    ("[[case]]\nname='a'\nscenario = 'nowhere'\n", "nowhere"),
    ("[[case]]\nname = 'a'\nsenario = 'test1'\n", "senario"),
    ("this is = not [toml\n", "TOML"),
]


def test_config_builds_the_adaptive_and_jump_test_filters():
    """In-process (no sweep): the config keys reach the filters, and a negative
    jump_window or process noise is refused."""
    import contforce as cf
    from contforce.apps.commands.sweep import ConfigError
    from contforce.apps import build_filter
    from contforce.apps.commands.sweep import parse_config

    text = """
[[case]]
name = "a"
filter = "adaptive"
change_threshold = 20.0
relinearize = 3
[[case]]
name = "r"
filter = "recursive"
jump_window = 12
process_force_sigma_mN = 0.0
[[case]]
name = "w"
filter = "window"
"""
    a, r, w = parse_config(text).cases
    Q = np.eye(5) * 1e-6
    robot = cf.PlanarTendonRobot()
    fa, fr, fw = (build_filter(c.params, Q, robot) for c in (a, r, w))
    assert isinstance(fa, cf.AdaptiveWindowMAP) and fa.max_window == 100 and fa.threshold == 20.0
    assert fa.relinearize == 3 and isinstance(fw, cf.SlidingWindowMAP) and fw.relinearize is None
    assert np.allclose(np.asarray(fa.P_F0), np.eye(2) * 0.2**2)
    assert isinstance(fr, cf.RecursiveEKF) and fr.jump_window == 12 and not np.any(np.asarray(fr.W_F))
    for bad in ("jump_window = -1", "process_force_sigma_mN = -2.0", "change_threshold = 0.0",
                "relinearize = 2", "filter = 'window'\nwindow = 10\nrelinearize = 10"):
        with pytest.raises(ConfigError, match="relinearize" if "relinearize" in bad else bad.split()[0]):
            parse_config(f"[[case]]\nname = 'x'\n{bad}\n")


@pytest.mark.parametrize("text, key", BAD_CONFIGS)
def test_bad_config_exits_2_naming_the_key_and_leaves_dir_untouched(tmp_path, run_cli, text, key):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    status, _, err = run_cli("sweep", cfg, "--out", out)
    assert status == 2
    assert key in err and err.count("\n") == 1, err
    assert sorted(os.listdir(out)) == ["keep.txt"] and (out / "keep.txt").read_text() == "mine"


def test_unreadable_config_and_bad_override(tmp_path, run_cli):
    status, _, err = run_cli("sweep", tmp_path / "missing.toml", "--out", tmp_path / "o")
    assert status == 2 and "missing.toml" in err
    status, _, err = run_cli("sweep", "--out", tmp_path / "o", "--trials", 0)
    assert status == 2 and "--trials" in err
    status, _, err = run_cli("sweep", "--out", tmp_path / "o", "--devices", 5)
    assert status == 2 and "--devices" in err and err.count("\n") == 1
    for bad in ("4/3", "0/2", "1-2"):
        status, _, err = run_cli("sweep", "--out", tmp_path / "o", "--part", bad)
        assert status == 2 and "--part must be I/N" in err
    status, _, err = run_cli("sweep", "--out", tmp_path / "o", "--part", "1/2", "--merge")
    assert status == 2 and "--merge" in err
    status, _, err = run_cli("sweep", "--out", tmp_path / "o", "--merge")  # nothing there yet
    assert status == 2 and "holds no results" in err
    status, _, err = run_cli("sweep", "--out", tmp_path / "o", "--process-id", 1)
    assert status == 2 and "--process-id only apply with --distributed" in err
    status, _, err = run_cli("sweep", "--out", tmp_path / "o", "--distributed", "--num-processes", 2,
                             "--process-id", 2)
    assert status == 2 and "process id must be in 0..1, got 2" in err
    # this process has started JAX already: refused with JAX's reason, nothing written
    status, _, err = run_cli("sweep", "--out", tmp_path / "o", "--distributed", "--coordinator",
                             "127.0.0.1:1", "--num-processes", 2, "--process-id", 0)
    assert status == 2 and "could not start multi-process JAX" in err and "before any JAX" in err
    assert not (tmp_path / "o").exists()


def _start(args, env):
    return subprocess.Popen([sys.executable, "-m", "contforce.apps.cli", *map(str, args)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _kill_after_first_chunk(args, out, env, owned=lambda marker: True):
    """Start a sweep and SIGKILL it as soon as one of its own chunks (`owned`) is done."""
    proc = _start(args, env)
    deadline = time.time() + 500
    while not any(owned(os.path.basename(m)) for m in glob.glob(str(out / ".progress" / "*.done"))):
        assert proc.poll() is None and time.time() < deadline, "the sweep ended before a chunk was written"
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()


@pytest.mark.slow
def test_kill_resume_chunk_sizes_and_devices_give_identical_results(tmp_path, run_cli, subprocess_env):
    """A job array of two parts run at once into one store (chunks of 20; part 2 a
    real subprocess on 4 devices, SIGKILLed after its first chunk, part 1 meanwhile in
    this process), part 2 rerun on one device, and an uninterrupted run sharded over 4
    devices (chunks of 32) give byte-identical summaries and identical stored results;
    `--merge` refuses, naming the missing chunks, until every part is done."""
    import threading

    import jax
    import xarray as xr

    assert len(jax.devices()) == 4  # tests/conftest.py
    big = GRID.replace("trials = 8", "trials = 40")
    cfg32, cfg20 = tmp_path / "c32.toml", tmp_path / "c20.toml"
    cfg32.write_text(big)
    cfg20.write_text(big.replace("chunk_trials = 32", "chunk_trials = 20"))
    chunks = 4 * 2  # 4 configurations, 40 trials in chunks of 20

    resumed = tmp_path / "resumed"
    part = lambda i: ["sweep", cfg20, "--out", resumed, "--part", f"{i}/2"]  # noqa: E731

    def of_part_2(marker):  # chunk j of the sweep's list (2 per configuration) is part j % 2 + 1
        c, k = (int(x) for x in re.findall(r"\d+", marker))
        return (c * 2 + k) % 2 == 1

    failures = []

    def kill_part_2():
        try:
            _kill_after_first_chunk(part(2), resumed, subprocess_env, owned=of_part_2)
        except BaseException as e:  # re-raised below, in the test's thread
            failures.append(e)

    killer = threading.Thread(target=kill_part_2)
    killer.start()
    try:
        status, _, err = run_cli(*part(1))  # meanwhile, here: its chunks only, no summary
    finally:
        killer.join()
    if failures:
        raise failures[0]
    assert status == 0, err
    done = glob.glob(str(resumed / ".progress" / "*.done"))
    assert 1 <= sum(of_part_2(os.path.basename(m)) for m in done) < chunks // 2 and len(done) < chunks
    assert not (resumed / "summary.csv").exists()
    status, _, err = run_cli("sweep", cfg20, "--out", resumed, "--merge")
    assert status == 2 and f"{chunks - len(done)} of {chunks} chunks are missing" in err
    status, out, err = run_cli(*part(2), "--devices", 1)  # the rerun part finishes last: it writes the summary
    assert status == 0, err
    assert "on 1 cpu device(s)" in out
    assert len(glob.glob(str(resumed / ".progress" / "*.done"))) == chunks

    four = tmp_path / "four"
    status, out, err = run_cli("sweep", cfg32, "--out", four)
    assert status == 0, err
    assert "on 4 cpu device(s)" in out

    summary = (four / "summary.csv").read_bytes()
    assert (resumed / "summary.csv").read_bytes() == summary
    status, _, err = run_cli("sweep", cfg20, "--out", resumed, "--merge")  # nothing missing: the same summary
    assert status == 0, err
    assert (resumed / "summary.csv").read_bytes() == summary
    a, b = (xr.open_zarr(d / "results.zarr") for d in (resumed, four))
    for name in ("F_est", "F_cov", "ok"):
        np.testing.assert_array_equal(a[name].values, b[name].values)
    ref = four

    # a different config pointed at the same DIR is refused, and nothing is changed
    before = sorted(p.name for p in (ref / ".progress").iterdir())
    status, _, err = run_cli("sweep", cfg20, "--out", ref)
    assert status == 2 and "different config" in err
    assert (ref / "summary.csv").read_bytes() == summary
    assert sorted(p.name for p in (ref / ".progress").iterdir()) == before


@pytest.mark.slow
def test_two_processes_write_what_one_process_writes(tmp_path, run_cli, subprocess_env):
    """`--distributed` with two real local processes (JAX's gloo CPU collectives, two
    CPU devices each): process 0 alone writes DIR and prints, and the summary and every
    stored array are byte-identical to a one-process run on this process's 4 devices."""
    import socket

    import xarray as xr

    cfg = tmp_path / "small.toml"
    # device_batch 32, as in GRID: the one-process run here loads the grid test's
    # program (4 devices, 32 trials each per call); the two processes compile theirs.
    cfg.write_text(GRID.replace("trials = 8", "trials = 24").replace("chunk_trials = 32", "chunk_trials = 16")
                   .replace("average = [1, 4]", "average = 4").replace("position_sigma_mm = [0.5, 2.0]",
                                                                        "position_sigma_mm = 2.0"))
    with socket.socket() as s:  # a free port for the coordinator
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(subprocess_env, JAX_NUM_CPU_DEVICES="2")
    procs = [subprocess.Popen(
        [sys.executable, "-m", "contforce.apps.cli", "sweep", cfg, "--out", tmp_path / "two", "--no-progress",
         "--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in (0, 1)]
    status, _, err = run_cli("sweep", cfg, "--out", tmp_path / "one", "--no-progress")  # meanwhile, here
    assert status == 0, err
    outs = [proc.communicate(timeout=500) for proc in procs]
    for proc, (_, err) in zip(procs, outs):
        assert proc.returncode == 0, err
    assert "on 4 cpu device(s) in 2 processes" in outs[0][0] and "final RMSE" in outs[0][0]
    assert "contforce" not in outs[1][0]  # process 1 computes its shards and prints nothing

    one, two = tmp_path / "one", tmp_path / "two"
    assert (two / "summary.csv").read_bytes() == (one / "summary.csv").read_bytes()
    assert (two / "config.json").read_bytes() == (one / "config.json").read_bytes()
    a, b = (xr.open_zarr(d / "results.zarr") for d in (one, two))
    for name in ("F_est", "F_cov", "ok", "F_true"):
        np.testing.assert_array_equal(a[name].values, b[name].values)


def test_progress_lines_come_at_least_every_interval(capsys):
    """Redirected output gets a progress line every `every` seconds from a background
    thread, even while one long compiled call runs, and a last one at the end."""
    import time

    from contforce.apps.commands.sweep import ProgressLines

    with ProgressLines(100, 20, enabled=True, every=0.05) as lines:
        lines.describe("case")
        time.sleep(0.3)  # one long call: no update meanwhile
        lines.update(30)
    err = capsys.readouterr().err.splitlines()
    assert len(err) >= 4 and all(line.startswith("contforce sweep: ") for line in err)
    assert "20/100 trials (20 %)" in err[0] and "50/100 trials (50 %)" in err[-1] and "'case'" in err[-1]
    with ProgressLines(10, 0, enabled=False, every=0.01):
        time.sleep(0.05)
    assert capsys.readouterr().err == ""
