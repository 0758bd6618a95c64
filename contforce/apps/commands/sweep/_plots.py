"""The sweep's standard plots: force error vs step per configuration, and an
overview of final RMSE against the Cramér–Rao bound."""

from __future__ import annotations

import re
import os
from pathlib import Path

import numpy as np


def safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", name).strip("_") or "config"


def _save(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}.png")  # parts may write at once
    fig.savefig(tmp)
    tmp.replace(path)


def plot_sweep(store, prepared, rows, folder: Path, *, max_trials: int = 20000) -> list[Path]:
    """Write `error_<name>.png` per configuration and `overview.png`; returns the paths.
    The percentile bands use the first `max_trials` trials."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from contforce import plot as cfp

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    with plt.rc_context(cfp.STYLE):
        for c, (item, row) in enumerate(zip(prepared.items, rows)):
            F_est, F_cov, ok = store.read(c, 0, min(store.num_trials, max_trials))
            err = np.where(ok[..., None], F_est - store.F_true[c][None], np.nan)
            fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
            cfp.plot_error_bands(a1, err, crlb=item["crlb"])
            a1.set_title(f"{row['name']}: force error over {len(F_est)} trials")
            a1.legend(loc="upper right")
            med = np.nanmedian(F_est, axis=0)
            lo, hi = np.nanpercentile(F_est, [5, 95], axis=0)
            t = np.arange(F_est.shape[1])
            colors = ("tab:orange", "tab:purple", "tab:green", "tab:brown", "tab:pink", "tab:olive")
            for i, name in enumerate(prepared.robot.load_names):
                color = colors[i % len(colors)]
                a2.fill_between(t, lo[:, i] * 1e3, hi[:, i] * 1e3, color=color, alpha=0.2, lw=0)
                a2.plot(t, med[:, i] * 1e3, color=color, lw=1.2, label=f"median {name} estimate (5–95 %)")
                a2.plot(t, store.F_true[c][:, i] * 1e3, color=color, ls="--", lw=1.0, label=f"true {name}")
            a2.set_xlabel("step")
            a2.set_ylabel("force (mN)")
            a2.set_title(f"filter {row['filter']!r}, scenario {row['scenario']!r}")
            a2.legend(loc="best")
            path = folder / f"error_{safe_name(row['name'])}.png"
            _save(fig, path)
            plt.close(fig)
            paths.append(path)

        fig, ax = plt.subplots(figsize=(max(5, 0.6 * len(rows) + 2), 3.6), layout="constrained")
        x = np.arange(len(rows))
        ax.bar(x - 0.2, [r["final_force_rmse_mN"] for r in rows], 0.4, color=cfp.FORCE_COLOR,
               label="final force RMSE")
        ax.bar(x + 0.2, [r["final_force_crlb_mN"] for r in rows], 0.4, color="tab:green",
               label="Cramér–Rao bound")
        ax.set_xticks(x, [r["name"] for r in rows], rotation=30 if len(rows) > 4 else 0, ha="right"
                      if len(rows) > 4 else "center")
        ax.set_ylabel("force (mN)")
        ax.set_title("final force RMSE against the Cramér–Rao bound")
        ax.legend()
        path = folder / "overview.png"
        _save(fig, path)
        plt.close(fig)
        paths.append(path)
    return paths
