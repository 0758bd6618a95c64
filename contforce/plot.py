"""Plotting on a matplotlib Axes: robots, uncertainty ellipses, filter runs.

Every function draws on the `ax` it is given and returns the artists it made, so
users compose their own figures. The spatial robot is drawn in 3-D
(`figure_3d`, `plot_spatial_robot`, `plot_force_arrow_3d`, `plot_force_ellipsoid`). Lengths are drawn in mm and forces in mN (the
library itself is SI). One style for every figure contforce writes:

    import matplotlib.pyplot as plt, contforce as cf, contforce.plot as cfp
    fig, ax = plt.subplots()
    cfp.plot_robot(ax, cf.PlanarTendonRobot(), tau=[12e-3, 6e-3])
    p, S = cf.pose_from_actuation_uncertainty(robot, tau, 1e-6 * jnp.eye(2))
    cfp.plot_ellipse(ax, S, center=p[:2], k=3)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Colours: the paper draws tip-position ellipses in blue and force ellipses in red.
ROBOT_COLOR = "0.15"
POSE_COLOR = "tab:blue"
FORCE_COLOR = "tab:red"
TRUTH_COLOR = "0.2"
STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 130,
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
}


def figure(*args, **kwargs):
    """`plt.subplots(*args, **kwargs)` under contforce's style."""
    import matplotlib.pyplot as plt

    with plt.rc_context(STYLE):
        return plt.subplots(*args, **kwargs)


def _mm(a):
    return np.asarray(a, dtype=float) * 1e3


def backbone(robot, tau, F=(0.0, 0.0), *, num_points: int = 40) -> np.ndarray:
    """The backbone's points (K, 2) in m at actuation τ and tip force F."""
    import jax.numpy as jnp

    from .planar import solve_rod

    sol = solve_rod(robot, jnp.asarray(tau, dtype=float), jnp.asarray(F, dtype=float),
                    curve_points=num_points, throw=True)
    return np.asarray(sol.curve[:, :2])


def plot_robot(ax, robot, tau, F=(0.0, 0.0), *, color=ROBOT_COLOR, label=None, base=True, **kwargs):
    """Draw the backbone at (τ, F), in mm; returns the Line2D (and the base marker)."""
    pts = _mm(backbone(robot, tau, F))
    kwargs.setdefault("lw", 1.6)
    (line,) = ax.plot(pts[:, 0], pts[:, 1], color=color, label=label, **kwargs)
    artists = [line]
    if base:
        artists.append(ax.plot([0], [0], marker="s", color="0.3", ms=5, ls="none")[0])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    return artists


def plot_ellipse(ax, cov, center=(0.0, 0.0), *, k: float = 1.0, scale: float = 1e3,
                 color=POSE_COLOR, label=None, **kwargs):
    """Draw the kσ ellipse of a covariance (its leading 2×2 block) around `center`.
    `scale` converts units for drawing (1e3: m → mm or N → mN). Returns the Line2D."""
    from .analysis import ellipse

    _, _, pts = ellipse(np.asarray(cov, dtype=float), k=k, center=np.asarray(center, dtype=float)[:2],
                        num_points=120)
    pts = np.asarray(pts) * scale
    kwargs.setdefault("lw", 1.0)
    (line,) = ax.plot(pts[:, 0], pts[:, 1], color=color, label=label, **kwargs)
    return line


def plot_force_arrow(ax, tip, F, *, force_scale: float = 1.0, color=TRUTH_COLOR, label=None, **kwargs):
    """Draw the force F (N) as an arrow from `tip` (m): 1 mN of force is drawn as
    `force_scale` mm. Returns the FancyArrow."""
    tip, F = _mm(tip)[:2], _mm(F) * force_scale
    kwargs.setdefault("width", 0.35)
    kwargs.setdefault("head_width", 2.5)
    kwargs.setdefault("length_includes_head", True)
    return ax.arrow(tip[0], tip[1], F[0], F[1], color=color, label=label, **kwargs)


def plot_error_bands(ax, errors, *, steps=None, crlb=None, color=FORCE_COLOR, label="|error|"):
    """Percentile bands of the force error norm over trials.

    `errors` (N, T) error norms in N (or (N, T, 2) errors). Draws the 5–95 % and
    25–75 % bands, the median and the RMSE, in mN, and the Cramér–Rao level `crlb`
    (N) if given. Returns the artists."""
    e = np.asarray(errors, dtype=float)
    if e.ndim == 3:
        e = np.linalg.norm(e, axis=-1)
    t = np.arange(e.shape[1]) if steps is None else np.asarray(steps)
    p5, p25, p50, p75, p95 = np.nanpercentile(e * 1e3, [5, 25, 50, 75, 95], axis=0)
    rmse = np.sqrt(np.nanmean((e * 1e3) ** 2, axis=0))
    arts = [
        ax.fill_between(t, p5, p95, color=color, alpha=0.15, lw=0, label="5–95 %"),
        ax.fill_between(t, p25, p75, color=color, alpha=0.3, lw=0, label="25–75 %"),
        ax.plot(t, p50, color=color, lw=1.2, label=f"median {label}")[0],
        ax.plot(t, rmse, color="k", lw=1.0, ls="--", label="RMSE")[0],
    ]
    if crlb is not None:
        arts.append(ax.axhline(float(crlb) * 1e3, color="tab:green", lw=1.0, ls=":", label="CRLB (final force)"))
    ax.set_xlabel("step")
    ax.set_ylabel("force error (mN)")
    ax.set_ylim(bottom=0)
    return arts


def plot_force_estimates(ax, F_est, F_cov=None, F_true=None, *, steps=None, k: float = 1.0, names=None):
    """One filter run: the load's estimates (T, d) with ±kσ bands from F_cov (T, d, d)
    and the true load (T, d), all in N, drawn in mN; `names` label the components
    (default Fx, Fy, Fz for up to three). Returns the artists."""
    F_est = np.asarray(F_est, dtype=float)
    d = F_est.shape[1]
    if names is None:
        names = ("Fx", "Fy", "Fz")[:d] if d <= 3 else tuple(f"F{i + 1}" for i in range(d))
    colors = ("tab:orange", "tab:purple", "tab:green", "tab:brown", "tab:pink", "tab:olive")
    t = np.arange(len(F_est)) if steps is None else np.asarray(steps)
    arts = []
    for i, name in enumerate(names):
        color = colors[i % len(colors)]
        arts.append(ax.plot(t, F_est[:, i] * 1e3, color=color, lw=1.2, label=f"{name} estimate")[0])
        if F_cov is not None:
            sd = np.sqrt(np.asarray(F_cov, dtype=float)[:, i, i]) * 1e3
            arts.append(ax.fill_between(t, F_est[:, i] * 1e3 - k * sd, F_est[:, i] * 1e3 + k * sd,
                                        color=color, alpha=0.2, lw=0, label=f"±{k:g}σ"))
        if F_true is not None:
            # interleaved dashes (each component's dash offset by the others'), so that
            # true components that coincide (Fx = Fy) all stay visible
            dash = (i * 3.0, (3.0, 3.0 * (len(names) - 1) or 3.0))
            arts.append(ax.plot(t, np.asarray(F_true)[:, i] * 1e3, color=color, lw=1.0, ls=dash,
                                label=f"true {name}")[0])
    ax.set_xlabel("step")
    ax.set_ylabel("force (mN)")
    return arts


def plot_load_profile(ax, load, estimate, covariance=None, truth=None, *, length: float, k: float = 2.0,
                      num_points: int = 121):
    """A distributed load along the backbone: the force density f(s) (mN/m, world
    x, y, z) of an estimated coefficient vector of `load` (a
    `cf.spatial.DistributedForce`), with ±kσ bands from its `covariance`, and the
    `truth`'s profile dashed, over s ∈ [0, `length`] (drawn in mm). Returns the
    artists."""
    s = np.linspace(0.0, float(length), num_points)
    colors = ("tab:orange", "tab:purple", "tab:green")
    if covariance is None:
        f, sd = np.asarray(load.profile(estimate, s)), None
    else:
        f, sd = (np.asarray(a) for a in load.profile(estimate, s, covariance))
    arts = []
    for i, axis in enumerate("xyz"):
        arts.append(ax.plot(s * 1e3, f[:, i] * 1e3, color=colors[i], lw=1.2, label=f"f{axis} estimate")[0])
        if sd is not None:
            arts.append(ax.fill_between(s * 1e3, (f[:, i] - k * sd[:, i]) * 1e3, (f[:, i] + k * sd[:, i]) * 1e3,
                                        color=colors[i], alpha=0.2, lw=0, label=f"±{k:g}σ"))
        if truth is not None:
            arts.append(ax.plot(s * 1e3, np.asarray(load.profile(truth, s))[:, i] * 1e3, color=colors[i], lw=1.0,
                                ls="--", label=f"true f{axis}")[0])
    ax.set_xlabel("arc length s (mm)")
    ax.set_ylabel("force density (mN/m)")
    return arts


def plot_force_error_sigma(ax, F_est, F_cov, F_true, *, steps=None, k: Sequence[float] = (1.0, 3.0)):
    """One filter run's error per axis (mN) with the filter's own ±σ and ±3σ bands:
    whether the reported uncertainty covers the error. Returns the artists."""
    e = (np.asarray(F_est) - np.asarray(F_true)) * 1e3
    sd = np.sqrt(np.stack([np.asarray(F_cov)[:, 0, 0], np.asarray(F_cov)[:, 1, 1]], axis=-1)) * 1e3
    t = np.arange(len(e)) if steps is None else np.asarray(steps)
    arts = []
    for i, (name, color) in enumerate((("Fx", "tab:orange"), ("Fy", "tab:purple"))):
        for kk in sorted(k, reverse=True):
            arts.append(ax.fill_between(t, -kk * sd[:, i], kk * sd[:, i], color=color,
                                        alpha=0.12 if kk > 1 else 0.22, lw=0,
                                        label=f"±{kk:g}σ {name}"))
        arts.append(ax.plot(t, e[:, i], color=color, lw=1.1, label=f"{name} error")[0])
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_xlabel("step")
    ax.set_ylabel("force error (mN)")
    return arts


def plot_filter_run(ax, robot, scenario, F_est, F_cov, *, steps: Sequence[int], poses=None,
                    force_scale: float = 0.5, k: float = 1.0):
    """A filter run drawn as the paper draws it (Figs. 5–8): at each of `steps`, the
    true backbone (grey), the true force as an arrow from the tip (1 mN drawn as
    `force_scale` mm), the force estimate's kσ ellipse (red) centred at the tip of
    the estimated force vector, and, if `poses` maps a step to the paper EKF's
    `(mean, cov)` (7, 7), its tip-position kσ ellipse (blue). Returns the artists."""
    F_est, F_cov = np.asarray(F_est), np.asarray(F_cov)
    tau, F = np.asarray(scenario.tau), np.asarray(scenario.F)
    arts = []
    for j, t in enumerate(steps):
        first = j == 0
        pts = backbone(robot, tau[t], F[t])
        arts.append(ax.plot(pts[:, 0] * 1e3, pts[:, 1] * 1e3, color="0.45", lw=1.0,
                            label="true backbone" if first else None)[0])
        tip = pts[-1]
        if np.linalg.norm(F[t]) > 0:
            arts.append(plot_force_arrow(ax, tip, F[t], force_scale=force_scale, color=TRUTH_COLOR,
                                         label="true force" if first else None, width=0.25, head_width=2.0))
        center = tip * 1e3 + F_est[t] * 1e3 * force_scale
        arts.append(plot_ellipse(ax, F_cov[t] * (1e3 * force_scale) ** 2 / 1e6, center=center / 1e3, k=k,
                                 color=FORCE_COLOR, label=f"force estimate {k:g}σ" if first else None))
        arts.append(ax.plot(*center, ".", color=FORCE_COLOR, ms=3)[0])
        if poses is not None and t in poses:
            mean, cov = poses[t]
            arts.append(plot_ellipse(ax, np.asarray(cov)[:2, :2], center=np.asarray(mean)[:2], k=k,
                                     color=POSE_COLOR, label=f"tip position {k:g}σ" if first else None))
    ax.plot([0], [0], marker="s", color="0.3", ms=5, ls="none")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.legend(loc="best", title=f"force: 1 mN = {force_scale:g} mm")
    return arts


# --- the spatial robot, in 3-D (an Axes with projection="3d") ----------------------------


def figure_3d(figsize=(5.5, 5.0)):
    """A figure with one 3-D Axes, under contforce's style."""
    import matplotlib.pyplot as plt

    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=figsize)
        return fig, fig.add_subplot(projection="3d")


def spatial_samples(robot, num_points: int = 32, discs: Sequence[float] = ()) -> tuple[float, ...]:
    """The arc lengths at which `plot_spatial_robot` samples the backbone (the same
    static tuple, so a `robot.backbone(..., at=spatial_samples(...))` call shares its
    compiled solve)."""
    L = robot.length_hint
    return tuple(sorted({*(float(s) for s in np.linspace(L / num_points, L, num_points)), *map(float, discs)}))


def plot_spatial_robot(ax, robot, tensions, force=None, moment=None, *, point_forces=(), num_points: int = 32,
                       tendons: bool = True, discs: Sequence[float] = (), color=ROBOT_COLOR, label=None):
    """Draw a `cf.SpatialTendonRobot`'s backbone at (tensions, tip force, tip moment,
    `point_forces`) in mm on a 3-D Axes, with its tendons (each its routing r(s) carried
    by the backbone's frames, up to where it ends) and markers at the arc lengths
    `discs`. Returns the artists."""
    import jax.numpy as jnp

    L = robot.length_hint
    at = spatial_samples(robot, num_points, discs)  # one solve: the drawing's samples and the discs together
    pts, Rs = robot.backbone(jnp.asarray(tensions, dtype=float), force, moment, at=at, point_forces=point_forces)
    pts = np.vstack([np.zeros(3), np.asarray(pts)])
    Rs = np.concatenate([np.eye(3)[None], np.asarray(Rs)])
    s = np.r_[0.0, at]
    arts = [ax.plot(*_mm(pts).T, color=color, lw=2.0, label=label)[0]]
    if tendons:
        for k, tendon in enumerate(robot.tendons):
            end = L if tendon.end is None else tendon.end
            keep = s <= end + 1e-12
            r = np.stack([np.asarray(tendon.routing(jnp.asarray(si))[0]) for si in s[keep]])
            path = pts[keep] + np.einsum("kij,kj->ki", Rs[keep], r)
            arts.append(ax.plot(*_mm(path).T, color=f"C{k}", lw=0.8, alpha=0.8,
                                label="tendons" if k == 0 else None)[0])
    if discs:
        rows = [at.index(float(d)) + 1 for d in discs]
        arts.append(ax.scatter(*_mm(pts[rows]).T, color=color, s=12, depthshade=False))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    _equal_3d(ax, _mm(pts))
    return arts


def plot_force_arrow_3d(ax, at, F, *, force_scale: float = 1.0, color=TRUTH_COLOR, label=None, **kwargs):
    """Draw a force F (N, world) as an arrow from `at` (m) on a 3-D Axes: 1 mN is drawn
    as `force_scale` mm. Returns the Quiver."""
    at, F = _mm(at), _mm(F) * force_scale
    kwargs.setdefault("arrow_length_ratio", 0.15)
    kwargs.setdefault("lw", 1.5)
    return ax.quiver(*at, *F, color=color, label=label, **kwargs)


def plot_force_ellipsoid(ax, cov, center, *, k: float = 3.0, force_scale: float = 1.0, color=FORCE_COLOR,
                         label=None, alpha: float = 0.25, **kwargs):
    """Draw the kσ ellipsoid of a force covariance `cov` (3, 3, N²) around `center` (m),
    on the scale of `plot_force_arrow_3d` (1 mN = `force_scale` mm): where the arrow's
    head may lie. Returns the surface."""
    cov = np.asarray(cov, dtype=float)
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 36), np.linspace(0, np.pi, 18))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    radii = k * np.sqrt(np.clip(w, 0, None)) * 1e3 * force_scale  # mN -> mm
    pts = sphere @ (V * radii).T + _mm(center)
    return ax.plot_surface(pts[..., 0], pts[..., 1], pts[..., 2], color=color, alpha=alpha, lw=0,
                           label=label, **kwargs)


def _equal_3d(ax, pts):
    """Equal scales on the three axes around the points (mm)."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, max(np.max(hi - lo) / 2, 1.0)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))


# --- calibration (`cf.calibration.calibrate`) --------------------------------------------------


def _calibration_points(fit, data):
    """Per configuration: the measured positions (mean of its rows) and the predicted
    ones (measured − residual), (C, K, D) each, in the sensor frame (m)."""
    model = fit.model
    D = np.asarray(fit.setup.frame_translation).shape[0]
    res, z = np.asarray(fit.residuals), np.asarray(data.outputs)
    cols, start = [], 0
    for part in getattr(model.output_space, "parts", (model.output_space,)):
        if type(part).__name__ == "Euclidean":
            cols.extend(range(start, start + part.size))
        start += part.size
    meas, pred = [], []
    for c in range(data.num_configs):
        rows = data.index == c
        with np.errstate(all="ignore"):
            m = np.nanmean(np.where(np.isnan(z[rows][:, cols]), np.nan, z[rows][:, cols]), axis=0)
            p = np.nanmean(z[rows][:, cols] - res[rows][:, cols], axis=0)
        meas.append(m.reshape(-1, D))
        pred.append(p.reshape(-1, D))
    return np.stack(meas), np.stack(pred)


def plot_calibration_points(ax, fit, data, *, label_configs: bool = True):
    """Draw each configuration's measured positions (markers) and the calibrated
    model's prediction of them (a line), in mm in the sensor's frame, on a 3-D Axes
    (or a 2-D one for a planar model). `fit` is a `cf.calibration.Calibration` of
    `data`. Returns the artists."""
    meas, pred = _calibration_points(fit, data)
    arts = []
    three = meas.shape[-1] == 3
    for c in range(meas.shape[0]):
        color = f"C{c % 10}"
        m, p = _mm(meas[c]), _mm(pred[c])
        if three:
            arts.append(ax.plot(*p.T, color=color, lw=1.2, label=f"{data.labels[c]}" if label_configs else None)[0])
            arts.append(ax.scatter(*m.T, color=color, s=10, marker="o", depthshade=False))
        else:
            arts.append(ax.plot(*p.T, color=color, lw=1.2, marker="+", ms=8,
                                label=f"{data.labels[c]}" if label_configs else None)[0])
            arts.append(ax.scatter(*m.T, color=color, s=10, marker="o"))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    if three:
        ax.set_zlabel("z (mm)")
        _equal_3d(ax, _mm(np.concatenate([meas.reshape(-1, 3), pred.reshape(-1, 3)])[
            np.all(np.isfinite(np.concatenate([meas.reshape(-1, 3), pred.reshape(-1, 3)])), axis=1)]))
    return arts


def plot_calibration_residuals(ax, fit, data):
    """Draw each configuration's residual distance (mm) at every measured point
    (point 1 … K; the distance between the mean measured and the predicted point).
    Returns the artists."""
    meas, pred = _calibration_points(fit, data)
    dist = _mm(np.linalg.norm(meas - pred, axis=-1))
    k = np.arange(1, dist.shape[1] + 1)
    arts = [ax.plot(k, dist[c], color=f"C{c % 10}", marker="o", ms=3, lw=1.0, label=str(data.labels[c]))[0]
            for c in range(dist.shape[0])]
    ax.set_xlabel("measured point")
    ax.set_ylabel("|measured − predicted| (mm)")
    ax.set_xticks(k)
    return arts
