"""`contforce estimate --static`: one load estimate per configuration of a static log
(the format `contforce calibrate` reads).

Each configuration's rows are repeated measurements of one static pose: the load is
their batch MAP (`cf.static_load_map`, the actuation estimated with it), under the
`[static]` prior. Where it acts: at `[static] candidates` (arc lengths, m) the most
probable of them by the Laplace evidence (`cf.compare_models`), else at the log's
`load_s` when it gives one, else the robot's own load (its tip force). A log that
also gives the load (`Fx, Fy, Fz`) is a check of a calibrated robot against known
weights: the estimate's Mahalanobis distance to it is written beside it.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from .._config import ConfigError, check_type, reject_unknown, table
from ..filters._entry import load_correlation

STATIC_KEYS = {
    "force_sigma_mN": (float, 200.0, "prior σ of each load component (mN)"),
    "candidates": (list, None, ("arc lengths (m) where the load may act (the spatial robot): the most probable by "
                                "the Laplace evidence is chosen per configuration; default the log's load_s, else "
                                "the robot's own load")),
}


def parse_static_table(raw, model) -> dict:
    """The validated `[static]` table (defaults filled)."""
    tab = table("static", raw or {})
    reject_unknown("static", tab, STATIC_KEYS)
    out = {k: (check_type(f"static.{k}", tab[k], kind) if k in tab else default)
           for k, (kind, default, _) in STATIC_KEYS.items()}
    if not out["force_sigma_mN"] > 0:
        raise ConfigError(f"static.force_sigma_mN must be positive, got {out['force_sigma_mN']!r}")
    cands = out["candidates"]
    if cands is not None:
        if not cands or not all(isinstance(s, (int, float)) and not isinstance(s, bool) for s in cands):
            raise ConfigError(f"static.candidates must be a list of arc lengths (m), got {cands!r}")
        if not hasattr(model, "point_load_candidates"):
            raise ConfigError(f"static.candidates: the {type(model).__name__} takes no point loads along its body")
        try:
            model.point_load_candidates([float(s) for s in cands])
        except ValueError as error:
            raise ConfigError(f"static.candidates: {error}") from None
        out["candidates"] = [float(s) for s in cands]
    return out


def _on_setup(model, robot_like):
    """`robot_like` seen through `model`'s setup when `model` is a calibrated rig."""
    import equinox as eqx

    from contforce import calibration as cal

    if isinstance(model, cal.SetupModel):
        return eqx.tree_at(lambda m: m.setup.model, model, robot_like)
    return robot_like


def static_estimates(model, robot, data, Q, static: dict) -> list[dict]:
    """One estimate per configuration of `data` (a `cf.calibration.StaticData` read
    in `model`'s output coordinates): `model` the robot or a calibrated rig on it."""
    import jax
    import jax.numpy as jnp

    import contforce as cf

    P_F0 = (static["force_sigma_mN"] * 1e-3) ** 2  # per axis, correlated as the load says (a distributed load)
    correlation = load_correlation(robot)
    if correlation is not None:
        P_F0 = P_F0 * jnp.asarray(correlation)
    missing = np.isnan(data.outputs).any(axis=1)
    if missing.any():
        i = int(np.flatnonzero(missing)[0])
        raise ConfigError(f"contforce estimate --static: row {i + 1} (configuration {data.labels[data.index[i]]!r}) "
                          "has an empty output cell; a static estimate needs every output of every row")
    cands = static["candidates"]
    models = None if cands is None else [_on_setup(model, m) for m in robot.point_load_candidates(cands)]
    # each row's measurement in the model's layout (its outputs, then its actuation)
    measurements = np.asarray(jax.vmap(robot.measurement)(jnp.asarray(data.outputs), jnp.asarray(data.tensions)))
    rows = []
    for c, label in enumerate(data.labels):
        zs = jnp.asarray(measurements[data.index == c])
        at, posterior = None, math.nan
        if models is not None:
            comp = cf.compare_models(models, zs, Q, P_F0=P_F0)
            k = int(comp.best)
            est = jax.tree_util.tree_map(lambda a: a[k], comp.estimates)
            at, posterior = cands[k], float(comp.posterior[k])
        else:
            s = data.load_at[c] if data.load_at is not None else None
            m = model if s is None else _on_setup(model, robot.estimating("point", s))
            at = s
            est = cf.static_load_map(m, zs, Q, P_F0=P_F0)
        F, P = np.asarray(est.F), np.asarray(est.F_cov)
        row = dict(config=label, rows=int(zs.shape[0]), at=at, posterior=posterior, F=F, F_cov=P,
                   ok=bool(est.ok), known=None, mahalanobis=math.nan, known_at=None)
        if data.load is not None:
            known = data.load[c]
            row["known"], row["known_at"] = known, data.load_at[c] if data.load_at is not None else None
            diff = F - known
            row["mahalanobis"] = float(math.sqrt(max(diff @ np.linalg.solve(P, diff), 0.0)))
        rows.append(row)
    return rows


def write_static_estimates(path: Path, rows: list[dict], names: tuple[str, ...]) -> None:
    """`static_estimates.csv`: per configuration its label, rows, where the load acts
    (`at_m`, empty: the robot's own load) and the candidate's posterior, the load
    (N) and its covariance's upper triangle (N²), `ok`, and with a known load in the
    log the known load and the Mahalanobis distance to it."""
    from .. import atomic_write

    d = len(names)
    pairs = [(i, j) for i in range(d) for j in range(i, d)]
    cov_names = [f"var_{names[i]}" if i == j else f"cov_{names[i]}{names[j]}" for i, j in pairs]
    known = rows and rows[0]["known"] is not None
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["config", "rows", "at_m", "posterior", *names, *cov_names, "ok",
                *([f"known_{n}" for n in names] + ["known_at_m", "mahalanobis"] if known else [])])
    num = lambda v: "" if v is None or (isinstance(v, float) and math.isnan(v)) else repr(float(v))  # noqa: E731
    for r in rows:
        w.writerow([r["config"], r["rows"], num(r["at"]), num(r["posterior"]), *(repr(float(v)) for v in r["F"]),
                    *(repr(float(r["F_cov"][i, j])) for i, j in pairs), int(r["ok"]),
                    *([*(repr(float(v)) for v in r["known"]), num(r["known_at"]), num(r["mahalanobis"])]
                      if known else [])])
    atomic_write(path, buf.getvalue())


def print_static_summary(rows: list[dict], names: tuple[str, ...]) -> None:
    print(f"contforce: {len(rows)} static configurations, {sum(not r['ok'] for r in rows)} failed")
    for r in rows:
        sd = np.sqrt(np.diag(r["F_cov"])) * 1e3
        where = "" if r["at"] is None else f" at s = {r['at']:.4g} m"
        if not math.isnan(r["posterior"]):
            where += f" (p = {r['posterior']:.3f})"
        load = ", ".join(f"{n} = {r['F'][i] * 1e3:.2f} ± {sd[i]:.2f} mN" for i, n in enumerate(names))
        check = "" if r["known"] is None else f"; {r['mahalanobis']:.2f} σ from the logged load"
        print(f"  {r['config']}: {load}{where}{check}")
