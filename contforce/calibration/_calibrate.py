r"""Calibration: the MAP of a model's uncertain parameters from static data, its
Laplace covariance, and what the data cannot tell apart.

Unknowns are the parameters' coordinates $u$ (`AbstractParameter`) and the true
actuation $\tau_c$ of each configuration $c$ (its rows measure it with noise). With
$h_c(u, \tau_c)$ the setup's prediction of configuration $c$ in the sensor's frame
(`Setup.to_sensor` of `model.predict(s \odot \tau_c, F_c)`, $s$ the tension scale,
$F_c$ the known load) and row $i$ measuring $z_i$ of configuration $c(i)$,

$$(\hat u, \hat\tau) = \arg\min\ \sum_i \big\|z_i \ominus [h_{c(i)}(u, \tau_{c(i)});
  \tau_{c(i)}]\big\|^2_{Q^{-1}} + \|u - u_0\|^2_{\Sigma_0^{-1}},$$

solved by `optimistix.LevenbergMarquardt` on the whitened residuals, whose Jacobian
comes from forward-mode differentiation through the rod's solve (exact, through the
implicit function theorem). With $A$ that Jacobian at the MAP, the Laplace covariance
is $(A^\top A)^{-1}$ and the marginal covariance of $u$ its leading block.

**Per-configuration nuisance.** Parameters given as `per_configuration` have their
own coordinates $w_c$ in every configuration, each with the parameter's prior
($w_c \sim N(w_0, \mathrm{diag}(\sigma^2))$, independent across configurations),
applied on top of the shared ones: a tension scale with a tight prior per day or per
configuration lets data recorded on different days share one calibration. They are
unknowns like $\tau_c$ and are marginalised like them in the covariance and the
identifiability report; the calibrated `setup` holds the shared parameters only.

**Identifiability.** The data's information on $u$, the actuation (and any
per-configuration nuisance, with its prior) marginalised (a Schur complement of
$A^\top A$ without the prior on $u$), whitened by the prior
$\Sigma_0^{1/2}$, has eigenvalues $\lambda_k$: along an eigenvector the posterior
variance is $1/(1 + \lambda_k)$ of the prior's. A direction with $\lambda_k$ below
`threshold` (default 1: the data say less than the prior) is reported as not
identifiable: the split of its parameters is the prior's, not the data's (a
stiffness and a tension scale enter shape data only through their ratio).
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from ..core import RESULTS, Euclidean, check_covariance, check_model, first_failure, symmetrize
from ..core import with_finite_check
from ._data import StaticData
from ._parameters import AbstractParameter, SensorFrame, Setup, frame_dim, setup_at


class Calibration(eqx.Module):
    r"""The result of `calibrate`.

    **Fields:** `setup`: the calibrated `Setup` (its `model` is the calibrated
    robot); `nominal`: the setup calibrated from; `parameters`; `names` (p,): the coordinates' names; `u` (p,) and `u_cov` (p, p): their
    MAP and Laplace covariance; `actuation` (C, n): each configuration's estimated
    true measured actuation; `residuals` (N, size): measured − predicted output per row
    (sensor frame, NaN where missing; an orientation's as its rotation vector);
    `config_rmse` (C,) and `rmse`: the positions' RMS residual per coordinate (m),
    per configuration and pooled; `information` (p,) and `directions` (p, p): the
    eigenvalues (ascending) and eigenvectors (columns, in prior-whitened
    coordinates) of the data's whitened information on u; `identifiable` (p,): each
    direction's eigenvalue ≥ `threshold`; `chi2`: the data's whitened squared
    residual; `num_steps`; `result`: a `cf.RESULTS`. With `per_configuration`
    parameters: `per_configuration`, `nuisance_names` (q,), `nuisance` (C, q) and
    `nuisance_sigma` (C, q): each configuration's MAP coordinates and their posterior
    σ (empty, q = 0, without).
    """

    setup: Setup
    nominal: Setup
    parameters: tuple[AbstractParameter, ...]
    names: tuple[str, ...] = eqx.field(static=True)
    u: Float[Array, " p"]
    u_cov: Float[Array, "p p"]
    prior_mean: Float[Array, " p"]
    prior_sigma: Float[Array, " p"]
    actuation: Float[Array, "C n"]
    residuals: Float[Array, "N size"]
    config_rmse: Float[Array, " C"]
    rmse: Float[Array, ""]
    information: Float[Array, " p"]
    directions: Float[Array, "p p"]
    identifiable: Bool[Array, " p"]
    chi2: Float[Array, ""]
    num_steps: Int[Array, ""]
    result: RESULTS
    per_configuration: tuple[AbstractParameter, ...] = ()
    nuisance_names: tuple[str, ...] = eqx.field(static=True, default=())
    nuisance: Float[Array, "C q"] | None = None
    nuisance_sigma: Float[Array, "C q"] | None = None

    @property
    def ok(self):
        return self.result == RESULTS.successful

    @property
    def model(self):
        """The calibrated model."""
        return self.setup.model

    @property
    def sigma(self) -> Float[Array, " p"]:
        """The coordinates' posterior σ."""
        return jnp.sqrt(jnp.diag(self.u_cov))

    @property
    def correlation(self) -> Float[Array, "p p"]:
        s = self.sigma
        return self.u_cov / (s[:, None] * s[None, :])

    def values(self) -> list[tuple[str, float, float]]:
        """Each coordinate's `(name, value, σ)`: for a log-scale parameter the scale
        and its σ by the delta method, else the coordinate itself (SI, rad)."""
        return _values(self.parameters, self.names, self.u, self.sigma, self.setup.model)

    def nuisance_values(self) -> list[list[tuple[str, float, float]]]:
        """Per configuration, each per-configuration coordinate's `(name, value, σ)`
        as `values` gives them."""
        return [_values(self.per_configuration, self.nuisance_names, w, s, self.setup.model)
                for w, s in zip(np.asarray(self.nuisance), np.asarray(self.nuisance_sigma))]

    def unidentifiable(self) -> list[dict[str, float]]:
        """The directions the data cannot separate: for each, the coordinates' weights
        (prior-whitened, unit length, largest first; entries under 0.05 left out)."""
        out = []
        V = np.asarray(self.directions)
        for k in np.flatnonzero(~np.asarray(self.identifiable)):
            v = V[:, k] * np.sign(V[np.argmax(np.abs(V[:, k])), k])
            order = np.argsort(-np.abs(v))
            out.append({self.names[i]: float(v[i]) for i in order if abs(v[i]) >= 0.05})
        return out


def _values(parameters, names, u, sigma, model) -> list[tuple[str, float, float]]:
    out, k = [], 0
    u, sig = np.asarray(u), np.asarray(sigma)
    for p in parameters:
        m = p.dim(model)
        val = np.asarray(p.value(jnp.asarray(u[k:k + m])))
        scale = np.where(np.isclose(val, u[k:k + m]), 1.0, val)  # d exp(u) = exp(u) du
        for j in range(m):
            out.append((names[k + j], float(val[j]), float(scale[j] * sig[k + j])))
        k += m
    return out


def calibrate(model, data: StaticData, parameters: Sequence[AbstractParameter], Q, *,
              per_configuration: Sequence[AbstractParameter] = (), setup: Setup | None = None,
              initial_frame: bool = True, max_steps: int = 100, rtol: float = 1e-8, atol: float = 1e-8,
              threshold: float = 1.0) -> Calibration:
    """Calibrate `parameters` of `model` (a `cf.AbstractForceModel`) from static
    `data` (see the module docstring). `Q` is one row's measurement covariance in the
    measurement's tangent space (outputs, then the actuators; the model's
    `measurement_space`); with missing outputs its output block must be diagonal.
    `setup` is the nominal setup (default `Setup(model)`: unit tension scales, the
    sensor frame the base's). `per_configuration`: parameters with their own
    coordinates in each configuration (see the module docstring; not a
    `SensorFrame`). With a `SensorFrame` parameter and `initial_frame`, the
    frame starts at the rigid fit of the measured positions to the nominal model's
    (each configuration's mean). Never raises once started: a failed solve or no
    convergence within `max_steps` is reported in `result`."""
    check_model(model, "calibrate: model")
    if not isinstance(data, StaticData):
        raise TypeError(f"calibrate: data must be a cf.calibration.StaticData, got {type(data).__name__}")
    data.check(model)
    parameters = tuple(parameters)
    if not parameters:
        raise ValueError("calibrate: give at least one parameter to calibrate")
    for k, p in enumerate(parameters):
        if not isinstance(p, AbstractParameter):
            raise TypeError(f"calibrate: parameters[{k}] must be a parameter (e.g. cf.calibration.StiffnessScale), "
                            f"got {type(p).__name__}")
        p.check(model)
    names = tuple(n for p in parameters for n in p.names(model))
    if len(set(names)) != len(names):
        raise ValueError(f"calibrate: a parameter is given twice ({', '.join(names)})")
    per_configuration = tuple(per_configuration)
    for k, p in enumerate(per_configuration):
        if not isinstance(p, AbstractParameter) or isinstance(p, SensorFrame):
            raise TypeError(f"calibrate: per_configuration[{k}] must be a parameter other than a SensorFrame, "
                            f"got {type(p).__name__}")
        p.check(model)
    nuisance_names = [n for p in per_configuration for n in p.names(model)]
    if len(set(nuisance_names)) != len(nuisance_names):
        raise ValueError(f"calibrate: a per-configuration parameter is given twice ({', '.join(nuisance_names)})")
    if sum(isinstance(p, SensorFrame) for p in parameters) > 1:
        raise ValueError("calibrate: give at most one SensorFrame")
    mt = model.measurement_space.dim
    check_covariance("calibrate: Q", Q, mt)
    Q = np.asarray(Q, dtype=float)
    k = model.output_space.dim
    if np.isnan(data.outputs).any() and not np.allclose(Q[:k, :k], np.diag(np.diag(Q[:k, :k]))):
        raise ValueError("calibrate: with missing outputs the output block of Q must be diagonal")
    _check_orientation_missing(model, data)
    d, D = model.load_dim, frame_dim(model)
    if data.load_frame == "sensor" and d % D:
        raise ValueError(f"calibrate: a load in the sensor frame must be {D}-vectors, the model's load has {d}")
    if int(max_steps) < 1:
        raise ValueError(f"calibrate: max_steps must be >= 1, got {max_steps!r}")
    setup = Setup(model) if setup is None else setup
    if not isinstance(setup, Setup):
        raise TypeError(f"calibrate: setup must be a cf.calibration.Setup, got {type(setup).__name__}")

    problem = _Problem(setup, parameters, per_configuration, _groups(model, data), jnp.asarray(data.index),
                       jnp.asarray(data.tensions), jnp.asarray(data.outputs), jnp.asarray(data.config_loads(d)),
                       data.load_frame == "sensor", jnp.linalg.cholesky(jnp.asarray(Q)))
    u0 = np.asarray(problem.prior_mean())
    if initial_frame and any(isinstance(p, SensorFrame) for p in parameters):
        u0 = _initial_frame(problem, u0, data)
    w0 = jnp.broadcast_to(problem.nuisance_mean(), (data.num_configs, problem.nuisance_mean().shape[0]))
    x0 = (jnp.asarray(u0), jnp.asarray(data.config_mean_tensions()), w0)
    return _calibrate(problem, x0, int(max_steps), float(rtol), float(atol), float(threshold))


def _check_orientation_missing(model, data):
    """An orientation (quaternion) must be measured whole or not at all."""
    start = 0
    for part in getattr(model.output_space, "parts", (model.output_space,)):
        block = np.isnan(data.outputs[:, start:start + part.size])
        if part.size > 1 and not isinstance(part, Euclidean):
            partial = block.any(axis=1) & ~block.all(axis=1)
            if partial.any():
                raise ValueError(f"calibrate: row {int(np.flatnonzero(partial)[0])} has part of an orientation "
                                 "missing (give all of qw, qx, qy, qz or none)")
        start += part.size


def _groups(model, data):
    """Configurations by where their load acts: `((arc length or None, indices), …)`."""
    by = {}
    for c, s in enumerate(data.load_at):
        by.setdefault(s, []).append(c)
    for s in by:
        if s is not None:
            model.estimating("point", s)  # checks the arc length
    return tuple((s, np.asarray(cs)) for s, cs in by.items())


class _Problem(eqx.Module):
    setup: Setup
    parameters: tuple
    per_configuration: tuple
    groups: tuple
    index: Int[Array, " N"]
    tensions: Float[Array, "N n"]
    outputs: Float[Array, "N size"]
    loads: Float[Array, "C d"]
    load_in_sensor: bool = eqx.field(static=True)
    L_Q: Float[Array, "mt mt"]

    def prior_mean(self):
        return jnp.concatenate([p.prior_mean(self.setup) for p in self.parameters])

    def prior_sigma(self):
        return jnp.concatenate([p.prior_sigma(self.setup.model) for p in self.parameters])

    def nuisance_mean(self):
        return jnp.concatenate([jnp.zeros(0)] + [p.prior_mean(self.setup) for p in self.per_configuration])

    def nuisance_sigma(self):
        return jnp.concatenate([jnp.ones(0)] + [p.prior_sigma(self.setup.model) for p in self.per_configuration])

    def setup_at(self, u):
        return setup_at(self.setup, self.parameters, u)

    def residuals(self, x):
        """The whitened residual vector (the priors' rows: u's, then each
        configuration's nuisance; then each row's), the sensor-frame predictions (C,
        size) and the solves' result."""
        u, tau, w = x
        setup = self.setup_at(u)
        nuisance = (self.per_configuration, w) if self.per_configuration else None
        values, status = predict_configs(setup, self.groups, tau, self.loads, self.load_in_sensor, nuisance)
        if nuisance is None:
            h_out = jax.vmap(setup.to_sensor)(values)
        else:
            h_out = jax.vmap(lambda wc, v: setup_at(setup, self.per_configuration, wc).to_sensor(v))(w, values)
        model = setup.model

        def row(c, z_out, z_tau):
            h = model.measurement(h_out[c], tau[c])
            z = jnp.concatenate([jnp.where(jnp.isnan(z_out), h_out[c], z_out), z_tau])
            return jsl.solve_triangular(self.L_Q, model.residual(z, h), lower=True)

        r = jax.vmap(row)(self.index, self.outputs, self.tensions)
        prior = (u - self.prior_mean()) / self.prior_sigma()
        nuisance_prior = (w - self.nuisance_mean()[None, :]) / self.nuisance_sigma()[None, :]
        return jnp.concatenate([prior, nuisance_prior.reshape(-1), r.reshape(-1)]), h_out, status


def predict_configs(setup: Setup, groups, tau, loads, load_in_sensor: bool, nuisance=None):
    """Each configuration's output in the base frame (C, size) and the solves'
    result (one for all): configuration c at actuation `tau[c]` (measured; the
    setup's tension scale applied) under `loads[c]` (in the sensor's frame if
    `load_in_sensor`; the setup's load transmission applied), `groups` saying where each configuration's load acts;
    `nuisance = (parameters, w)` applies configuration c's coordinates `w[c]` of
    per-configuration parameters on top of `setup`."""
    if load_in_sensor:
        D = setup.frame_translation.shape[0]
        loads = jax.vmap(lambda F: jax.vmap(setup.to_base)(F.reshape(-1, D)).reshape(-1))(loads)
    loads = setup.load_transmission * loads
    per, w = nuisance if nuisance is not None else ((), jnp.zeros((tau.shape[0], 0)))
    values = jnp.zeros((tau.shape[0], setup.model.output_space.size))
    status = RESULTS.successful
    for s, cs in groups:
        def one(wc, t, f):
            sc = setup_at(setup, per, wc)
            model = sc.model if s is None else sc.model.estimating("point", s)
            return model.predict(sc.tension_scale * t, f)

        pred = jax.vmap(one)(w[cs], tau[cs], loads[cs])
        values = values.at[cs].set(pred.value)
        group = first_failure(pred.result)
        status = RESULTS.where(group != RESULTS.successful, group, status)
    return values, status


#: `predict_configs`, compiled (one program per setup structure and data layout).
predict_configs_jit = eqx.filter_jit(predict_configs)


def _initial_frame(problem: _Problem, u0, data: StaticData):
    """u0 with the sensor frame's coordinates set to the rigid (Kabsch) fit of the
    configurations' mean measured positions to the nominal model's."""
    setup = problem.setup_at(jnp.asarray(u0))
    values, status = predict_configs_jit(setup, problem.groups, jnp.asarray(data.config_mean_tensions()),
                                         problem.loads, problem.load_in_sensor)
    if not bool(status == RESULTS.successful):
        return u0
    D = frame_dim(setup.model)
    base, sensor = [], []
    measured = np.full((data.num_configs, data.outputs.shape[1]), np.nan)
    for c in range(data.num_configs):
        rows = data.outputs[data.index == c]
        seen = ~np.isnan(rows).all(axis=0)
        measured[c, seen] = np.nanmean(rows[:, seen], axis=0)
    start = 0
    for part in getattr(setup.model.output_space, "parts", (setup.model.output_space,)):
        if isinstance(part, Euclidean):
            b = np.asarray(values)[:, start:start + part.size].reshape(-1, D)
            s = measured[:, start:start + part.size].reshape(-1, D)
            keep = np.all(np.isfinite(s), axis=1)
            base.append(b[keep])
            sensor.append(s[keep])
        start += part.size
    base, sensor = np.concatenate(base), np.concatenate(sensor)
    fit = kabsch(sensor, base)
    if fit is None:
        return u0
    k, out = 0, np.array(u0, dtype=float)
    for p in problem.parameters:
        m = p.dim(setup.model)
        if isinstance(p, SensorFrame):
            out[k:k + m] = p.coordinates_of(problem.setup, *fit)
        k += m
    return out


def kabsch(source: np.ndarray, target: np.ndarray):
    """The rotation R and translation t minimising Σ‖target − (R source + t)‖²
    (points as rows, D = 2 or 3), or None when the points do not fix a rotation."""
    source, target = np.asarray(source, float), np.asarray(target, float)
    D = source.shape[1]
    if source.shape[0] < D:
        return None
    ms, mt = source.mean(axis=0), target.mean(axis=0)
    H = (source - ms).T @ (target - mt)
    U, S, Vt = np.linalg.svd(H)
    if S[min(D - 2, len(S) - 1)] <= 1e-12 * max(S[0], 1e-300):
        return None
    sign = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0] * (D - 1) + [sign]) @ U.T
    return R, mt - R @ ms


def _materialised(f):
    """`f` (a vector to a vector) whose derivative is its Jacobian matrix, built by
    `jax.jacfwd`: a linearisation of it holds a matrix, not the transposable trace of
    the rod's solve, so the Levenberg–Marquardt step compiles the solve's forward-mode
    derivative only."""

    @jax.custom_jvp
    def g(v):
        return f(v)

    @g.defjvp
    def g_jvp(primals, tangents):
        (v,), (dv,) = primals, tangents
        A, r = jax.jacfwd(lambda w: (f(w), f(w)), has_aux=True)(v)
        return r, A @ dv

    return g


@eqx.filter_jit
def _calibrate(problem: _Problem, x0, max_steps: int, rtol: float, atol: float, threshold: float):
    flat0, unflatten = jax.flatten_util.ravel_pytree(x0)
    residual = _materialised(lambda v: problem.residuals(unflatten(v))[0])
    sol = optx.least_squares(lambda v, _: residual(v), optx.LevenbergMarquardt(rtol=rtol, atol=atol), flat0,
                             max_steps=max_steps, throw=False)
    flat = sol.value
    x = unflatten(flat)
    # The Jacobian at the solution: the one the last accepted step linearised.
    A = sol.state.f_info.jac.as_matrix()
    r, h_out, status = problem.residuals(x)
    p = x[0].shape[0]
    C, q = x[2].shape
    info = symmetrize(A.T @ A)
    cov = symmetrize(jnp.linalg.inv(info))
    # The data's information on u, the actuation and the nuisance (with its prior)
    # marginalised, prior-whitened.
    A_d = A[p:]
    I_d = A_d.T @ A_d
    I_uu, I_ut, I_tt = I_d[:p, :p], I_d[:p, p:], I_d[p:, p:]
    F_u = I_uu - I_ut @ jnp.linalg.solve(I_tt, I_ut.T)
    S = problem.prior_sigma()
    lam, V = jnp.linalg.eigh(symmetrize(S[:, None] * F_u * S[None, :]))
    # Residuals in the sensor frame and the positions' RMS.
    model = problem.setup.model
    space = model.output_space
    res = jax.vmap(lambda z, c: space.residual(jnp.where(jnp.isnan(z), h_out[c], z), h_out[c]))(
        problem.outputs, problem.index)
    residuals, is_pos = _residual_table(space, res, problem.outputs)
    sq = jnp.where(is_pos[None] & ~jnp.isnan(residuals), residuals, 0.0) ** 2
    cnt = (is_pos[None] & ~jnp.isnan(residuals)).astype(float)
    per_sq = jax.ops.segment_sum(jnp.sum(sq, axis=1), problem.index, C)
    per_cnt = jax.ops.segment_sum(jnp.sum(cnt, axis=1), problem.index, C)
    config_rmse = jnp.sqrt(per_sq / jnp.maximum(per_cnt, 1))
    rmse = jnp.sqrt(jnp.sum(per_sq) / jnp.maximum(jnp.sum(per_cnt), 1))
    solve_result = status
    converged = sol.result == optx.RESULTS.successful
    result = RESULTS.where(solve_result != RESULTS.successful, solve_result,
                           RESULTS.where(converged, RESULTS.successful, RESULTS.calibration_failed))
    result = with_finite_check(result, x[0], cov)
    chi2 = jnp.sum(r[p + C * q:] ** 2)
    # ravel order: u, τ (C n), w (C q)
    w_sigma = jnp.sqrt(jnp.diag(cov)[flat.shape[0] - C * q:]).reshape(C, q)
    nuisance_names = tuple(n for pc in problem.per_configuration for n in pc.names(model))
    return Calibration(problem.setup_at(x[0]), problem.setup, problem.parameters, _names(problem), x[0], cov[:p, :p],
                       problem.prior_mean(), S, x[1], residuals, config_rmse, rmse, lam, V, lam >= threshold,
                       chi2, sol.stats["num_steps"], result, problem.per_configuration, nuisance_names, x[2],
                       w_sigma)


def _names(problem):
    return tuple(n for p in problem.parameters for n in p.names(problem.setup.model))


def _residual_table(space, res, outputs):
    """The tangent residuals (N, dim) as a table of the output's coordinates (N,
    size): Euclidean coordinates as they are (NaN where missing), an orientation's
    rotation vector in its first three columns (NaN in the fourth); and which columns
    are positions."""
    pieces, is_pos, t, c = [], [], 0, 0
    for part in getattr(space, "parts", (space,)):
        z = outputs[:, c:c + part.size]
        r = res[:, t:t + part.dim]
        missing = jnp.any(jnp.isnan(z), axis=1, keepdims=True) if part.size != part.dim else jnp.isnan(z)
        r = jnp.where(missing, jnp.nan, r)
        if part.size > part.dim:
            r = jnp.concatenate([r, jnp.full((r.shape[0], part.size - part.dim), jnp.nan)], axis=1)
        pieces.append(r)
        is_pos.extend([isinstance(part, Euclidean)] * part.size)
        t, c = t + part.dim, c + part.size
    return jnp.concatenate(pieces, axis=1), jnp.asarray(is_pos)
