"""Writes the notebooks from the cell sources below and executes them, so that they
are committed with their outputs (figures included), which the repository page and the
documentation site show: python notebooks/_make.py [NAME ...]"""

from pathlib import Path

import sys

import nbformat as nbf
from nbclient import NotebookClient

HERE = Path(__file__).parent


def nb(cells):
    book = nbf.v4.new_notebook()
    book.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    book.cells = [nbf.v4.new_markdown_cell(c[3:]) if c.startswith("md:") else nbf.v4.new_code_cell(c)
                  for c in cells]
    return book


PAPER = [
    """md:# Reproducing Rucker & Webster (IROS 2011)

Every figure of the paper's Sections II–IV, regenerated with contforce, and each of the
paper's claims checked in a sentence against what the run shows. The same figures come
from `contforce figures --out DIR`.""",
    """import matplotlib.pyplot as plt
import numpy as np
import jax.numpy as jnp
import contforce as cf
from contforce.apps.commands import figures

robot = cf.PlanarTendonRobot()
p = robot.tip_pose(jnp.array([12e-3, 6e-3]), jnp.zeros(2))
print("tip pose at tau = [12, 6] mN m:", np.asarray(p) * [1e3, 1e3, 1], "(mm, mm, rad)")
assert np.allclose(np.asarray(p), [0.215324, 0.098939, 0.687777], atol=1e-6)""",
    """md:## Figs. 3 and 4: tip uncertainty from actuation and from a tip force (eqs. 12, 14)

**Claim:** the linearised covariances J Σ_τ Jᵀ and C Σ_F Cᵀ describe the tip's spread.
The Monte Carlo tips below lie along the ellipses' long axes; the ellipses are very
thin, and the sampled tips curve away from the linearisation, so fewer than the nominal
98.9 % fall inside 3σ — the legend reports the measured fraction.""",
    """fig3 = figures.figure_uncertainty("actuation")
fig4 = figures.figure_uncertainty("force")
plt.show()""",
    """md:## Figs. 5–8: the paper's EKF on its two tests

**Claim (test 1):** with Q the filter converges towards the true force after the jump;
with the 10-average sensor and Q/10 its force ellipses are smaller and flatter (more
direction dependent). **Claim (test 2):** with Q it converges poorly along the stiff
direction; with the 100-average sensor it converges.""",
    """runs = {name: figures.paper_run(name) for name in figures.RUNS}
for name, run in runs.items():
    figures.figure_run(name, run)
F_true = {name: np.asarray(run["scenario"].F[-1]) for name, run in runs.items()}
final = {name: np.linalg.norm(run["F_est"][-1] - F_true[name]) * 1e3 for name, run in runs.items()}
area = {name: np.sqrt(np.linalg.det(run["F_cov"][-1])) * 1e6 for name, run in runs.items()}
for name in runs:
    print(f"{name}: final |error| {final[name]:6.2f} mN, final force ellipse area ~ {area[name]:8.2f} mN^2")""",
    """# test 1: the better sensor reports a smaller force ellipse (as the paper says)
assert area["fig6"] < area["fig5"]
# test 2: the better sensor converges where Q does not
assert final["fig8"] < 0.25 * final["fig7"]
print("the paper's qualitative claims hold in this run")""",
    """md:A single run is an anecdote: `contforce sweep --out results` runs these four cases
as a Monte Carlo sweep and reports RMSE, NEES, coverage and the Cramér–Rao bound.""",
]

TUTORIAL = [
    """md:# contforce in ten minutes

The model, its Jacobians, uncertainty ellipses, a filter, a small Monte Carlo and a
custom scenario. SI units throughout (m, rad, N, N m).""",
    """import matplotlib.pyplot as plt
import jax, jax.numpy as jnp, numpy as np
import contforce as cf
import contforce.plot as cfp

robot = cf.PlanarTendonRobot()          # the paper's robot: L = 242 mm, d = 0.8 mm, E = 210 GPa
tau = jnp.array([12e-3, 6e-3])          # tendon moments (N m)
F = jnp.array([0.03, 0.03])             # tip force (N)
p = robot.tip_pose(tau, F)
J, C = robot.jacobians(tau, F)          # dp/dtau and dp/dF by jax.jacfwd through the solver
print("p =", p)
print("singular values of C's position rows:", jnp.linalg.svd(C[:2], compute_uv=False))""",
    """md:C is ill-conditioned: a force along the backbone barely moves the tip. The
derivatives are exact, so they agree with finite differences of the solver:""",
    """h = 1e-6
fd = (robot.tip_pose(tau, F + jnp.array([h, 0])) - robot.tip_pose(tau, F - jnp.array([h, 0]))) / (2 * h)
print(np.asarray(C[:, 0]), np.asarray(fd))
assert np.allclose(C[:, 0], fd, rtol=1e-5)""",
    """md:## Uncertainty ellipses (paper eq. 14)""",
    """p0, S = cf.pose_from_force_uncertainty(robot, tau, jnp.zeros(2), 1e-4 * jnp.eye(2))
semi_axes, angle, _ = cf.ellipse(S, k=3)
print("3-sigma semi-axes (mm):", np.asarray(semi_axes) * 1e3, "angle (deg):", float(jnp.degrees(angle)))
fig, ax = cfp.figure(figsize=(5, 4))
cfp.plot_robot(ax, robot, tau)
cfp.plot_ellipse(ax, S, center=p0[:2], k=3, label="3σ")
ax.legend();""",
    """md:## A filter on one noisy run, and a small Monte Carlo""",
    """Q = jnp.diag(jnp.array([1e-6, 1e-6, np.radians(1.0) ** 2, 1e-6, 1e-6]))
scenario = cf.paper_test2()
z_true, ok = cf.true_measurements(robot, scenario)
zs = cf.simulate_measurements(jax.random.PRNGKey(0), z_true, Q, 100)
filt = cf.RecursiveEKF(Q / 100, W_tau=jnp.eye(2) * (0.5e-3) ** 2, W_F=jnp.eye(2) * (2e-3) ** 2)
out = cf.run_filter(filt, robot, zs)
fig, ax = cfp.figure(figsize=(6, 3.5))
cfp.plot_force_estimates(ax, out.F_mean, out.F_cov, scenario.F)
ax.legend(ncols=3, fontsize=7);""",
    """mc = cf.monte_carlo(robot, scenario, filt, Q, num_trials=32, num_average=100)
bound = cf.scenario_force_crlb(robot, scenario, Q / 100, static_from=49)
print(f"final RMSE {mc.metrics['final_rmse'] * 1e3:.2f} mN, Cramér-Rao bound {float(cf.rms(bound)) * 1e3:.2f} mN, "
      f"NEES {mc.metrics['final_nees']:.2f}")
assert mc.metrics["final_rmse"] >= 0.9 * float(cf.rms(bound))""",
    """md:## A custom scenario, as data

The same table works in a sweep config (`[scenarios.NAME]`).""",
    """wave = cf.scenario_from_spec({   # 100 steps, like the paper's tests: the same compiled filter
    "name": "wave", "steps": 100,
    "tau_mNm": [{"kind": "hold", "value": [8.0, 4.0]}, {"kind": "sinusoid", "amplitude": [4.0, 2.0], "period": 30}],
    "force_mN": [{"kind": "ramp", "from": [0.0, 0.0], "to": [20.0, -10.0], "start": 0, "stop": 30}],
})
z_true, ok = cf.true_measurements(robot, wave)
zs = cf.simulate_measurements(jax.random.PRNGKey(1), z_true, Q, 100)
out = cf.run_filter(filt, robot, zs)
print("final estimate (mN):", np.asarray(out.F_mean[-1]) * 1e3, "true:", np.asarray(wave.F[-1]) * 1e3)
assert bool(jnp.all(out.ok))""",
]

SENSORS = [
    """md:# How accurate must the sensors be?

The paper asks for "guidelines for how accurate sensors must be ... to achieve force
sensing", and for the directions in which it is impossible. Here the answer comes from
the Cramér–Rao bound and its gradients, all by `jax.grad`/`jax.jacfwd` through the
solver. `contforce sensors --out DIR` writes the same study as CSV and plots.""",
    """import matplotlib.pyplot as plt
import jax, jax.numpy as jnp, numpy as np
import contforce as cf

robot = cf.PlanarTendonRobot()
tau, F = jnp.array([12e-3, 6e-3]), jnp.zeros(2)
# the paper's sensors, as the mean of 100 measurements: sigma = (1 mm, 1 mm, 1 deg, 1 mNm, 1 mNm) / 10
sig = jnp.array([1e-3, 1e-3, np.radians(1.0), 1e-3, 1e-3]) / 10""",
    """md:## The ill-conditioning of C, and the sensable directions""",
    """d = cf.sensable_directions(robot, tau, F, sig)
print("C's position singular values (m/N):", np.asarray(d.compliance_singular_values))
print("force sigma along the bound's principal directions (mN):", np.asarray(d.sigma) * 1e3)
print("least observable force direction:", np.asarray(d.directions[:, 1]))
theta = float(robot.tip_pose(tau, F)[2])
print("backbone tangent at the tip:", [np.cos(theta), np.sin(theta)])""",
    """md:The least observable direction is (nearly) along the backbone at the tip: the rod
is inextensible, so an axial force hardly moves the tip. Over the workspace:""",
    """g = 31
t1 = t2 = np.linspace(-15e-3, 15e-3, g)
bm = cf.bound_map(robot, cf.workspace_grid(t1, t2), F, sig)
worst = np.asarray(bm.worst_sigma).reshape(g, g) * 1e3
fig, ax = plt.subplots(figsize=(5, 4))
from matplotlib.colors import LogNorm
im = ax.imshow(np.where(np.isfinite(worst), worst, np.nan), origin="lower", extent=[-15, 15, -15, 15],
               norm=LogNorm(), aspect="auto")
fig.colorbar(im, label="worst-direction force σ (mN)")
ax.set_xlabel("τ1 (mN m)"); ax.set_ylabel("τ2 (mN m)");
print("best configuration in the grid: %.2f mN, worst finite: %.0f mN" % (np.nanmin(worst), np.nanmax(worst[np.isfinite(worst)])))""",
    """md:## Which sensor improvement buys most""",
    """s = cf.bound_sensitivities(robot, tau, F, sig)
for name, e in zip(cf.sensor_names(robot), np.asarray(s.elasticity)):
    print(f"{name:6s} elasticity {e:.3f}")
print("sum:", float(jnp.sum(s.elasticity)), "(the bound is homogeneous of degree 1 in the sigmas)")""",
    """md:## The required accuracy for 5 mN in every direction""",
    """r = cf.required_pose_scale(robot, tau, F, sig, 5e-3)
print(f"pose sigmas must shrink by {float(r.scale):.3f}: position <= {float(r.scale) * 0.1:.4f} mm, "
      f"angle <= {float(r.scale) * 0.1:.4f} deg; with a perfect pose sensor the actuator noise still "
      f"limits the bound to {float(r.limit) * 1e3:.2f} mN")
check = cf.worst_force_sigma(robot, tau, F, sig.at[:3].multiply(r.scale))
assert abs(float(check) - 5e-3) < 1e-9""",
    """md:## Spending a sensor budget (cost ∝ Σ 1/σ_i²)""",
    """taus = jnp.array([[12e-3, 6e-3], [6e-3, 3e-3], [-6e-3, -3e-3], [-12e-3, -6e-3]])
am = cf.bound_map(robot, taus, F, sig)
a = cf.allocate_budget(am.J, am.C, sig, sig**2)
for name, given, best in zip(cf.sensor_names(robot), np.asarray(sig), np.asarray(a.sigmas)):
    print(f"{name:6s} sigma x {best / given:.3g}")
print(f"mean worst force sigma: {float(a.baseline) * 1e3:.2f} -> {float(a.objective) * 1e3:.2f} mN at the same cost")
assert float(a.objective) < float(a.baseline)""",
]

SPATIAL = [
    """md:# Force sensing on the spatial robot: which disc does a weight hang from?

the disc load: the default spatial robot (the paper's 0.242 m spring-steel
backbone, four straight tendons at 8 mm) holds fixed tensions; a 5 g weight (49 mN)
hangs from one of its discs 3…10. A **shape sensor** (stereo cameras or EM sensors on
the ten discs, 0.5 mm per axis, plus the tensions at 0.125 N) takes the mean of 10
measurements per step for 20 steps. Each candidate disc is a model; the static-load
MAP of each (`cf.static_load_map`) gives its evidence, and `cf.compare_models` the
posterior over the discs.""",
    """import matplotlib.pyplot as plt
import jax, jax.numpy as jnp, numpy as np
import contforce as cf
import contforce.plot as cfp

robot = cf.SpatialTendonRobot(sensor="shape")       # the ten discs at L/10 ... L
discs = robot.sensor_at
candidates = robot.point_load_candidates(direction=[-1.0, 0.0, 0.0])   # discs 3..10, weight along -x
scenario = cf.disc_load(candidates[0])
tensions = scenario.tau[0]
weight = float(scenario.F[0, 0])
Q = np.diag(np.r_[np.full(3 * len(discs), 0.5e-3), np.full(robot.num_tendons, 0.125)] ** 2)  # docs/models.md
print(f"{len(candidates)} candidate discs at s = {np.round(np.asarray(discs[2:]) * 1e3, 1)} mm; "
      f"the weight {weight * 1e3:.2f} N·1e-3; measurement: {robot.measurement_space.dim} numbers")""",
    """md:## The weight at disc 8, in 3-D

The backbone with its tendons (each drawn along its routing, carried by the backbone's
frames) and the discs; the weight as an arrow (1 mN drawn as 1 mm), and around its head
the 3σ ellipsoid of the Cramér–Rao bound on a force free in 3-D at that disc, from
these 20 steps of the shape sensor (`cf.force_crlb` on the point-load model): the
weight's vertical and sideways components are resolved to about a millinewton, its
component along the backbone to tens.""",
    """P = jnp.array([-weight, 0.0, 0.0])
at8 = robot.estimating("point", discs[7])               # a free 3-D force at disc 8
bound = cf.force_crlb(at8, tensions, P, Q / 10, num_measurements=20)
print("3-sigma of the force bound along its principal axes (mN):",
      np.round(3 * np.sqrt(np.linalg.eigvalsh(np.asarray(bound))) * 1e3, 2))
fig, ax = cfp.figure_3d()
cfp.plot_spatial_robot(ax, robot, tensions, point_forces=[(discs[7], P)], discs=discs, label="weight at disc 8")
samples = cfp.spatial_samples(robot, discs=discs)    # the drawing's arc lengths: its solve, compiled once
pts, _ = robot.backbone(tensions, point_forces=[(discs[7], P)], at=samples)
at8_point = pts[samples.index(float(discs[7]))]
cfp.plot_force_arrow_3d(ax, at8_point, P, label="weight")
cfp.plot_force_ellipsoid(ax, bound, np.asarray(at8_point) + np.asarray(P), k=3)
ax.legend(fontsize=7);""",
    """md:## Direction known: the evidence picks the disc

Every disc in turn is the truth of two Monte Carlo trials (`cf.selection_monte_carlo`;
`benchmarks/disc_location.py` runs 50 per disc for the README, and the case of a force
free in 3-D, where neighbouring discs are harder to tell apart). the target is
the right disc in at least 95 % of trials; `predicted` is the union bound from each
rival disc's least χ² on the truth's noise-free measurements.""",
    """res = cf.selection_monte_carlo(candidates, scenario, Q, num_trials=2, num_average=10, seed=0)
for k in range(len(candidates)):
    print(f"disc {k + 3:2d}: right {res.accuracy[k]:.0%}, predicted >= {res.predicted_accuracy[k]:.1%}, "
          f"weight {np.mean(res.F_est[k, :, 0]) * 1e3:.2f} mN (true {weight * 1e3:.2f})")
assert np.all(res.accuracy == 1.0) and res.failures.sum() == 0
assert np.all(np.abs(res.F_est[..., 0] - weight) < 5e-3)""",
]

BOOKS = {"01_reproducing_the_paper": PAPER, "02_api_tutorial": TUTORIAL, "03_sensor_accuracy": SENSORS,
         "04_spatial_force_sensing": SPATIAL}

if __name__ == "__main__":
    for name in sys.argv[1:] or BOOKS:
        book = nb(BOOKS[name])
        NotebookClient(book, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}).execute()
        nbf.write(book, HERE / f"{name}.ipynb")
        print("wrote", name)
