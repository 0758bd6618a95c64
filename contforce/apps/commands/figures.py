"""The paper's figures, regenerated (`contforce figures --out DIR`).

- Fig. 3: the backbone at μ_τ = [12, 6] mN m and the σ and 3σ tip-position ellipses
  from Σ_τ = diag(1, 1) (mN m)² (eq. 12), with Monte Carlo tips as a check;
- Fig. 4: the same for a Gaussian tip force, Σ_F = diag(100, 100) mN² (eq. 14);
- Figs. 5–8: one Monte Carlo run of the paper's EKF on test 1 (Q; the 10-average
  sensor with Q/10) and test 2 (Q; the 100-average sensor with Q/100): the true
  backbone at selected steps, the true force at the tip (black arrow), the filter's
  tip-position ellipse (blue) and its force ellipse drawn at the tip of the force
  vector (red), as the paper draws them; beside it the force error per axis with
  the filter's own ±σ and ±3σ bands.
"""

from __future__ import annotations

import argparse
import functools
import math
from pathlib import Path

import numpy as np

PAPER_Q = np.diag([1e-6, 1e-6, math.radians(1.0) ** 2, 1e-6, 1e-6])
PAPER_SIGMA_F = np.eye(2) * 1e-4

#: (name, scenario, number averaged, steps drawn) for Figs. 5–8
RUNS = {
    "fig5": ("test1", 1, (0, 11, 22, 33, 44, 55, 66, 77, 88, 99)),
    "fig6": ("test1", 10, (0, 11, 22, 33, 44, 55, 66, 77, 88, 99)),
    "fig7": ("test2", 1, (0, 9, 19, 29, 39, 49, 99)),
    "fig8": ("test2", 100, (0, 9, 19, 29, 39, 49, 99)),
}


@functools.cache
def _compiled():
    """The compiled functions of the figures, built once per process (so that the four
    runs of Figs. 5-8 and the two of Figs. 3-4 trace and compile each only once): the
    Monte Carlo tips, the noise-free measurements, one checked step of the paper EKF."""
    import equinox as eqx
    import jax

    from contforce.core import raise_if_failed
    from contforce.estimation import paper_ekf_step
    from contforce.planar import solve_rod
    from contforce.simulation import true_measurements

    tips = eqx.filter_jit(lambda robot, taus, Fs: jax.vmap(lambda t, f: solve_rod(robot, t, f))(taus, Fs).tip_pose)
    step = eqx.filter_jit(paper_ekf_step)

    def update(model, z, F_prev, Q, Sigma_F):
        mean, cov, result = step(model, z, F_prev, Q, Sigma_F)
        raise_if_failed(result)
        return mean, cov

    return tips, eqx.filter_jit(true_measurements), update


def _samples_tips(robot, taus, Fs):
    return np.asarray(_compiled()[0](robot, taus, Fs)[:, :2])


def figure_uncertainty(kind: str, robot=None, *, num_samples: int = 300, seed: int = 0):
    """Fig. 3 (`kind="actuation"`) or Fig. 4 (`kind="force"`); returns the Figure."""
    import jax
    import jax.numpy as jnp
    import matplotlib.pyplot as plt

    from contforce import plot as cfp
    from contforce.analysis import pose_from_actuation_uncertainty, pose_from_force_uncertainty
    from contforce.planar import PlanarTendonRobot

    robot = PlanarTendonRobot() if robot is None else robot
    tau = jnp.array([12e-3, 6e-3])
    key = jax.random.PRNGKey(seed)
    with plt.rc_context(cfp.STYLE):
        fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
        if kind == "actuation":
            n, d = robot.num_actuators, robot.load_dim
            S = jnp.eye(n) * 1e-6
            p, Sp = pose_from_actuation_uncertainty(robot, tau, S)
            taus = tau[None] + jax.random.normal(key, (num_samples, n)) * 1e-3
            tips = _samples_tips(robot, taus, jnp.zeros((num_samples, d)))
            title = "Fig. 3: tip uncertainty from actuation, Σ_τ = diag(1, 1) (mN m)² (eq. 12)"
        else:
            d = robot.load_dim
            S = jnp.eye(d) * 1e-4
            p, Sp = pose_from_force_uncertainty(robot, tau, jnp.zeros(d), S)
            Fs = jax.random.normal(key, (num_samples, d)) * 1e-2
            tips = _samples_tips(robot, jnp.tile(tau, (num_samples, 1)), Fs)
            title = "Fig. 4: tip uncertainty from a tip force, Σ_F = diag(100, 100) mN² (eq. 14)"
        cfp.plot_robot(ax, robot, tau, label="backbone at the mean")
        ax.plot(tips[:, 0] * 1e3, tips[:, 1] * 1e3, ".", color="0.55", ms=2.5,
                label=f"{num_samples} Monte Carlo tips")
        cfp.plot_ellipse(ax, Sp, center=p[:2], k=1, label="1σ ellipse")
        cfp.plot_ellipse(ax, Sp, center=p[:2], k=3, ls="--", label="3σ ellipse")
        inside = _fraction_inside(tips - np.asarray(p[:2]), np.asarray(Sp)[:2, :2], 3.0)
        ax.set_title(title)
        ax.legend(loc="upper left", title=f"{inside:.1%} of samples inside 3σ")
        _zoom(ax, np.asarray(p[:2]), np.asarray(Sp)[:2, :2])
    return fig


def _fraction_inside(d, S, k):
    m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(S), d)
    return float(np.mean(m2 <= k**2))


def _zoom(ax, center, S):
    """An inset magnifying the tip region (the ellipses are small beside the robot)."""
    r = 4.0 * math.sqrt(np.linalg.eigvalsh(S)[-1]) * 1e3
    ins = ax.inset_axes([0.5, 0.05, 0.45, 0.45])
    for line in ax.get_lines():
        ins.plot(*line.get_data(), color=line.get_color(), ls=line.get_linestyle(), lw=line.get_linewidth(),
                 marker=line.get_marker(), ms=line.get_markersize())
    c = center * 1e3
    ins.set_xlim(c[0] - r, c[0] + r)
    ins.set_ylim(c[1] - r, c[1] + r)
    ins.set_aspect("equal")
    ins.set_title("tip, magnified (mm)", fontsize=7)
    ins.tick_params(labelsize=6)
    ax.indicate_inset_zoom(ins, edgecolor="0.4")


def paper_run(name: str, robot=None, *, seed: int = 0):
    """One Monte Carlo run of the paper's EKF for Fig. 5–8 `name`, trial 0 of
    `cf.monte_carlo(..., seed=seed)` (the same trial function): returns a dict of the
    scenario, measurements, estimates and the filter's full covariances at the drawn
    steps."""
    import jax.numpy as jnp

    from contforce.estimation import PaperEKF
    from contforce.planar import PlanarTendonRobot, paper_test1, paper_test2
    from contforce.simulation import run_trials, trial_measurements

    robot = PlanarTendonRobot() if robot is None else robot
    scen_name, N, steps = RUNS[name]
    scenario = paper_test1() if scen_name == "test1" else paper_test2()
    _, measure, update = _compiled()
    z_true, _ = measure(robot, scenario)
    Q = jnp.asarray(PAPER_Q)
    average = jnp.asarray(float(N))
    zs = trial_measurements(z_true, Q, average, seed, 0, robot.measurement_space)
    filt = PaperEKF(Q / N, jnp.asarray(PAPER_SIGMA_F))
    out = run_trials(filt, robot, z_true, Q, average, seed, jnp.arange(1))
    F_est, F_cov = np.asarray(out.F_mean[0]), np.asarray(out.F_cov[0])
    Sigma_F = jnp.asarray(PAPER_SIGMA_F)
    poses = {}
    for t in steps:
        F_prev = jnp.zeros(robot.load_dim) if t == 0 else jnp.asarray(F_est[t - 1])
        mean, cov = update(robot, zs[t], F_prev, Q / N, Sigma_F)
        poses[t] = (np.asarray(mean), np.asarray(cov))
    return dict(robot=robot, scenario=scenario, N=N, steps=steps, zs=np.asarray(zs), F_est=F_est, F_cov=F_cov,
                poses=poses)


def figure_run(name: str, run: dict | None = None, *, force_scale: float = 0.5, seed: int = 0):
    """Fig. 5–8 `name` (see the module docstring); returns the Figure."""
    import matplotlib.pyplot as plt

    from contforce import plot as cfp

    run = paper_run(name, seed=seed) if run is None else run
    robot, scenario = run["robot"], run["scenario"]
    scen_name, N, steps = RUNS[name]
    with plt.rc_context(cfp.STYLE):
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5), layout="constrained",
                                      gridspec_kw=dict(width_ratios=[1.25, 1]))
        cfp.plot_filter_run(ax, robot, scenario, run["F_est"], run["F_cov"], steps=steps, poses=run["poses"],
                            force_scale=force_scale)
        sensor = "Q" if N == 1 else f"mean of {N} measurements, filter told Q/{N}"
        ax.set_title(f"Fig. {name[-1]}: paper {scen_name.replace('test', 'test ')}, {sensor}")
        cfp.plot_force_error_sigma(ax2, run["F_est"], run["F_cov"], np.asarray(scenario.F))
        e = np.linalg.norm(run["F_est"][-1] - np.asarray(scenario.F)[-1]) * 1e3
        ax2.set_title(f"force error with the filter's ±σ, ±3σ (final |error| {e:.1f} mN)")
        ax2.legend(loc="upper right", ncols=2)
    return fig


def write_figures(out: str | Path, *, seed: int = 0) -> list[Path]:
    """Write fig3.png … fig8.png into `out`; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = [("fig3", lambda: figure_uncertainty("actuation", seed=seed)),
            ("fig4", lambda: figure_uncertainty("force", seed=seed))]
    figs += [(name, (lambda name=name: figure_run(name, seed=seed))) for name in RUNS]
    paths = []
    for name, make in figs:
        fig = make()
        path = out / f"{name}.png"
        tmp = out / f".{name}.tmp.png"
        fig.savefig(tmp)
        tmp.replace(path)
        plt.close(fig)
        paths.append(path)
    return paths


# --- the command ---

PARSER = dict(help="regenerate the paper's Figs. 3-8 as PNGs",
              description="Write fig3.png ... fig8.png: the paper's figures, regenerated.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo runs (default 0)")


def run(args: argparse.Namespace) -> int:
    from .. import check_out_dir

    out = check_out_dir(args.out)
    paths = write_figures(out, seed=args.seed)
    print(f"contforce: wrote {', '.join(p.name for p in paths)} in {out}/")
    return 0
