"""`contforce figures` and the plotting functions."""

import matplotlib

matplotlib.use("Agg")
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.image import imread

import contforce as cf
import contforce.plot as cfp

pytestmark = pytest.mark.xdist_group("figures")  # one worker: the tests share compilations


@pytest.mark.slow
def test_figures_command_writes_six_pngs(tmp_path, run_cli):
    status, _, err = run_cli("figures", "--out", tmp_path / "f")
    assert status == 0, err
    for i in range(3, 9):
        img = imread(tmp_path / "f" / f"fig{i}.png")
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
        assert img[..., :3].std() > 0.05  # not blank


def test_the_figure_runs_are_trial_0_of_the_monte_carlo():
    """Figs. 5-8 draw trial 0 of `cf.monte_carlo` with the same seed (one trial function)."""
    from contforce.apps.commands.figures import PAPER_Q, PAPER_SIGMA_F, paper_run

    run = paper_run("fig6", seed=2)
    mc = cf.monte_carlo(cf.PlanarTendonRobot(), cf.paper_test1(), cf.PaperEKF(PAPER_Q / 10, PAPER_SIGMA_F), PAPER_Q,
                        num_trials=1, seed=2, num_average=10, batch_size=1)
    np.testing.assert_array_equal(run["F_est"], mc.F_est[0])
    np.testing.assert_array_equal(run["F_cov"], mc.F_cov[0])


def test_plotting_functions_return_artists_on_the_given_axes():
    robot = cf.PlanarTendonRobot()
    tau = jnp.array([12e-3, 6e-3])
    fig, ax = plt.subplots()
    arts = cfp.plot_robot(ax, robot, tau)
    assert arts and all(a.axes is ax for a in arts)
    line = cfp.plot_ellipse(ax, jnp.diag(jnp.array([4e-6, 1e-6])), center=(0.2, 0.1), k=3)
    xy = line.get_xydata()
    # a 3σ ellipse of σ = (2 mm, 1 mm) about (200, 100) mm
    assert line.axes is ax and np.ptp(xy[:, 0]) == pytest.approx(12.0, rel=1e-3)
    assert np.ptp(xy[:, 1]) == pytest.approx(6.0, rel=1e-3) and np.mean(xy[:, 0]) == pytest.approx(200, abs=0.2)
    err = np.abs(np.random.default_rng(0).standard_normal((50, 20))) * 1e-3
    bands = cfp.plot_error_bands(ax, err, crlb=1e-3)
    assert len(bands) == 5 and all(b.axes is ax for b in bands)
    T = 10
    F = np.zeros((T, 2))
    cov = np.tile(np.eye(2) * 1e-6, (T, 1, 1))
    assert all(a.axes is ax for a in cfp.plot_force_estimates(ax, F, cov, F))
    assert all(a.axes is ax for a in cfp.plot_force_error_sigma(ax, F, cov, F))
    scenario = cf.paper_test2(num_steps=T)
    fig2, ax2 = plt.subplots()
    arts = cfp.plot_filter_run(ax2, robot, scenario, F, cov, steps=[0, 9])
    assert arts and all(a.axes is ax2 for a in arts)
    plt.close("all")


def test_coinciding_true_loads_stay_visible():
    """Fx = Fy (the paper's forces): both dashed true-load lines show, interleaved,
    instead of the second hiding the first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb

    import contforce.plot as cfp

    T = 50
    F_true = np.full((T, 2), 0.03)
    fig, ax = plt.subplots(figsize=(4, 3), dpi=100)
    cfp.plot_force_estimates(ax, np.full((T, 2), -0.05), F_true=F_true)  # estimates far away
    ax.set_ylim(20, 40)
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3] / 255.0
    plt.close(fig)
    counts = [np.sum(np.all(np.abs(image - to_rgb(c)) < 0.08, axis=-1)) for c in ("tab:orange", "tab:purple")]
    assert min(counts) > 0.3 * max(counts) > 0, counts
