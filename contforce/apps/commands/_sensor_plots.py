"""The pictures of `contforce sensors` (matplotlib, imported when they are drawn)."""

from __future__ import annotations

import numpy as np


def _unit(key: str):
    from .sensors import _unit as unit

    return unit(key)


def plots(out, robot, tau, F, dirs, rows, grid, labels, bmap, rmap, alloc_rows, alloc, s, pose_keys, draw):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from contforce import plot as cfp

    t1, t2 = grid
    g = len(t1)
    xlabel, ylabel, k_act = labels
    ext = [t1[0] * k_act, t1[-1] * k_act, t2[0] * k_act, t2[-1] * k_act]
    ia, ib = (i - 1 for i in s["grid_actuators"])
    first = pose_keys[0]
    with plt.rc_context(cfp.STYLE):
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 4.2), layout="constrained")
        worst = np.asarray(bmap.worst_sigma).reshape(g, g) * 1e3
        finite = np.where(np.isfinite(worst), worst, np.nan)
        im = a1.imshow(finite, origin="lower", extent=ext, aspect="auto",
                       norm=LogNorm(vmin=np.nanmin(finite), vmax=np.nanmax(finite)), cmap="viridis")
        fig.colorbar(im, ax=a1, label="worst-direction force σ (mN)")
        a1.contour(t1 * k_act, t2 * k_act, finite, levels=[s["target_force_sigma_mN"]], colors="w", linewidths=1.2)
        a1.plot(float(tau[ia]) * k_act, float(tau[ib]) * k_act, "r*", ms=10, label="studied configuration")
        a1.set_xlabel(xlabel)
        a1.set_ylabel(ylabel)
        a1.set_title(f"Cramér–Rao bound over the workspace (white: {s['target_force_sigma_mN']} mN)")
        a1.legend(loc="upper left")
        scale = np.asarray(rmap.scale).reshape(g, g) * s[first]
        feas = np.asarray(rmap.feasible).reshape(g, g)
        shown = np.where(feas & np.isfinite(scale) & (scale > 0), scale, np.nan)
        im2 = a2.imshow(shown, origin="lower", extent=ext, aspect="auto", norm=LogNorm(), cmap="magma")
        others = ", ".join(k.split("_sigma")[0] for k in pose_keys[1:])
        fig.colorbar(im2, ax=a2, label=f"required {first.split('_sigma')[0]} σ ({_unit(first)[0]})"
                     + (f"; {others} σ scaled alike" if others else ""))
        a2.set_xlabel(xlabel)
        a2.set_ylabel(ylabel)
        a2.set_title(f"pose accuracy needed to resolve {s['target_force_sigma_mN']} mN (blank: impossible)")
        fig.savefig(out / "bound_map.png")
        plt.close(fig)

        m = len(rows)
        fig, (b1, b2) = plt.subplots(1, 2, figsize=(max(10.5, 0.35 * m * 2), 3.8), layout="constrained")
        names = [r[0] for r in rows]
        x = np.arange(len(names))
        b1.bar(x - 0.2, [r[4] for r in rows], 0.4, label="Cramér–Rao bound (worst direction)")
        if s["mc_trials"] > 0:
            b1.bar(x + 0.2, [r[7] for r in rows], 0.4, label=f"Monte Carlo RMSE, {s['mc_filter']} filter")
        b1.set_xticks(x, names, rotation=90 if m > 12 else 0)
        b1.set_ylabel("elasticity d log σ_F / d log σ_i")
        b1.set_title("which sensor improvement buys most")
        b1.legend()
        b2.bar(x - 0.2, [r[1] / r[1] for r in alloc_rows], 0.4, label="given", color="0.6")
        b2.bar(x + 0.2, [r[2] / r[1] for r in alloc_rows], 0.4, label="optimal (same budget)", color="tab:green")
        b2.set_yscale("log")
        b2.set_xticks(x, names, rotation=90 if m > 12 else 0)
        b2.set_ylabel("σ relative to the given sensor")
        b2.set_title(f"budget allocation: mean worst σ {float(alloc.baseline) * 1e3:.1f} → "
                     f"{float(alloc.objective) * 1e3:.1f} mN")
        b2.legend()
        fig.savefig(out / "sensitivities.png")
        plt.close(fig)

        _directions_plot(out, robot, tau, F, dirs, draw)


def _directions_plot(out, robot, tau, F, dirs, draw):
    """The force bound's 1σ ellipse (2-D) or ellipsoid (3-D) with its worst σ drawn
    as 20 mm, on the robot where the model entry says how (`study["draw"]`), else
    in force space: the short axes are the sensable directions."""
    import matplotlib.pyplot as plt

    from contforce import plot as cfp

    V, sg = np.asarray(dirs.directions), np.asarray(dirs.sigma)
    B = V @ np.diag(sg**2) @ V.T
    worst_mN = max(float(sg[-1]) * 1e3, 1e-12)
    label = f"force bound 1σ (worst {worst_mN:.1f} mN = 20 mm)"
    if draw is not None:
        fig, ax = draw(robot, tau, F, B, 20.0 / worst_mN, label)
    else:
        fig, ax = plt.subplots(figsize=(5.5, 5), layout="constrained")
        if len(sg) >= 2:
            cfp.plot_ellipse(ax, B[:2, :2], color=cfp.FORCE_COLOR, label="force bound 1σ (mN)")
            ax.set_xlabel(f"{robot.load_names[0]} (mN)")
            ax.set_ylabel(f"{robot.load_names[1]} (mN)")
            ax.set_aspect("equal")
            ax.autoscale()
        ax.legend(loc="lower left")
    ax.set_title("sensable (short axes) and insensable (long axes) force directions")
    fig.savefig(out / "directions.png")
    plt.close(fig)
