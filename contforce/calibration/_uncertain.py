r"""Model uncertainty carried into the estimates: the parameters of a `Setup` ride in
the load of an `UncertainModel`, and a *treatment* says what a filter does with them.

With the parameters' coordinates $u = u_0 + \delta u$, $\delta u \sim N(0,
\Sigma_u)$, $\Sigma_u = \mathrm{diag}(\sigma^2)$ (their prior, or a calibration's
posterior), the `UncertainModel`'s load is $x = [F;\ \delta u]$ and its output
$h(\tau, F, u_0 + \delta u)$ in the sensor's frame, with the exact Jacobian
$[C\ \ J_u]$ on $x$. Every filter runs on it unchanged:

- `EstimateParameters(random_walk)`: the filter estimates δu with the load, from
  the prior $N(0, \Sigma_u)$, constant or a slow random walk (σ per step).
- `ConsiderParameters()`: the recursive filters (EKF, IEKF, UKF) and the sliding
  window *consider* δu (the Schmidt–Kalman filter, and its batch form in a window):
  its mean stays at the prior's and its covariance
  $\Sigma_u$ is never reduced, but its cross-covariance with $(\tau, F)$ is
  carried across steps, so the load's covariance holds what the parameters'
  uncertainty costs, with its correlation from step to step (the same δu at every
  step), not as independent noise added to Q.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..core import AbstractForceModel, Linearization, Prediction
from ._bounds import _linearize
from ._model import AbstractSetupModel, SetupModel
from ._parameters import AbstractParameter, Setup, setup_at


class UncertainModel(AbstractSetupModel):
    r"""A `Setup` with uncertain parameters as a force-sensing model whose load is
    $[F\ (d);\ \delta u\ (p)]$ (see the module docstring): the parameters'
    coordinates are $u_0 + \delta u$.

    **Arguments:** `setup` (a `Setup`, or a bare model: a setup with unit tension
    scales and the sensor at the base); `parameters` (the uncertain parameters);
    `mean` (p,) and `sigma` (p,): $u_0$ and the σ of δu, default the parameters'
    priors (pass a calibration's `u` and `sigma` to carry its posterior; its
    correlations are dropped: give `covariance` (p, p) to keep them)."""

    setup: Setup
    parameters: tuple[AbstractParameter, ...]
    mean: Float[Array, " p"]
    covariance: Float[Array, "p p"]

    def __init__(self, setup: Setup | AbstractForceModel, parameters: Sequence[AbstractParameter], *,
                 mean: ArrayLike | None = None, sigma: ArrayLike | None = None,
                 covariance: ArrayLike | None = None):
        setup = setup if isinstance(setup, Setup) else Setup(setup)
        parameters = tuple(parameters)
        if not parameters:
            raise ValueError("UncertainModel: give at least one parameter")
        for p in parameters:
            if not isinstance(p, AbstractParameter):
                raise TypeError(f"UncertainModel: parameters must be cf.calibration parameters, got {type(p).__name__}")
            p.check(setup.model)
        self.setup, self.parameters = setup, parameters
        dim = sum(p.dim(setup.model) for p in parameters)
        self.mean = (jnp.concatenate([p.prior_mean(setup) for p in parameters]) if mean is None
                     else jnp.asarray(mean, dtype=float))
        if sigma is not None and covariance is not None:
            raise ValueError("UncertainModel: give sigma or covariance, not both")
        if covariance is None:
            s = (jnp.concatenate([p.prior_sigma(setup.model) for p in parameters]) if sigma is None
                 else jnp.asarray(sigma, dtype=float))
            covariance = jnp.diag(s**2) if s.ndim == 1 else s
        self.covariance = jnp.asarray(covariance, dtype=float)
        if self.mean.shape != (dim,) or self.covariance.shape != (dim, dim):
            raise ValueError(f"UncertainModel: the parameters have {dim} coordinates; got mean of shape "
                             f"{self.mean.shape} and covariance of shape {self.covariance.shape}")
        cov = np.asarray(self.covariance)
        if not (np.all(np.isfinite(cov)) and np.allclose(cov, cov.T)
                and np.all(np.linalg.eigvalsh(0.5 * (cov + cov.T)) > 0)):
            raise ValueError("UncertainModel: the parameters' covariance must be symmetric positive definite")

    @property
    def force_dim(self) -> int:
        """d, the load's own components (the parameters' δu follow them)."""
        return self.setup.model.load_dim

    @property
    def parameter_dim(self) -> int:
        """p, the parameters' coordinates."""
        return self.mean.shape[0]

    @property
    def parameter_names(self) -> tuple[str, ...]:
        model = self.setup.model
        return tuple(name for p in self.parameters for name in p.names(model))

    @property
    def load_dim(self) -> int:
        return self.force_dim + self.parameter_dim

    @property
    def load_names(self) -> tuple[str, ...]:
        return self.setup.model.load_names + tuple(f"d_{n}" for n in self.parameter_names)

    def nominal(self) -> SetupModel:
        """The setup at the parameters' mean, as a force-sensing model (load F only)."""
        return SetupModel(setup_at(self.setup, self.parameters, self.mean))

    def predict(self, actuation, load) -> Prediction:
        d = self.force_dim
        load = jnp.asarray(load, dtype=float)
        model = SetupModel(setup_at(self.setup, self.parameters, self.mean + load[d:]))
        return model.predict(actuation, load[:d])

    def linearize(self, actuation, load) -> Linearization:
        d = self.force_dim
        load = jnp.asarray(load, dtype=float)
        lin = _linearize(self.setup, self.parameters, jnp.asarray(actuation, dtype=float), load[:d],
                         self.mean + load[d:])
        return Linearization(lin.value, lin.J, jnp.concatenate([lin.C, lin.J_u], axis=1), lin.result)

    def load_prior(self, P_F) -> Float[Array, "k k"]:
        """The prior covariance of the load [F; δu]: blkdiag(`P_F`, Σ_u) (`P_F` (d, d)
        or a variance per axis)."""
        d = self.force_dim
        P_F = jnp.asarray(P_F, dtype=float)
        P_F = P_F * jnp.eye(d) if P_F.ndim == 0 else P_F
        return _blkdiag(P_F, self.covariance)


def _blkdiag(a, b):
    a, b = jnp.atleast_2d(a), jnp.atleast_2d(b)
    top = jnp.concatenate([a, jnp.zeros((a.shape[0], b.shape[1]))], axis=1)
    bottom = jnp.concatenate([jnp.zeros((b.shape[0], a.shape[1])), b], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def _as_matrix(value, d):
    value = jnp.asarray(value, dtype=float)
    return value * jnp.eye(d) if value.ndim == 0 else (jnp.diag(value) if value.ndim == 1 else value)


class AbstractTreatment(eqx.Module):
    """What a filter does with an `UncertainModel`'s parameters (a strategy)."""

    @abc.abstractmethod
    def filter(self, filt, model: UncertainModel):
        """The filter `filt`, built for the load F alone (its prior, process noise and
        initial load of dimension d), made to run on `model` (load [F; δu])."""


def _widen(filt, model: UncertainModel, rest):
    """`filt` with its load-sized fields widened to [F; δu]: the prior (`P_F0` or the
    paper filter's `Sigma_F`) by Σ_u, the force random walk `W_F` by `rest`, the
    initial load `F0` by zeros (δu starts at 0: the parameters at their mean)."""
    d = model.force_dim
    names, values = [], []
    for name in ("P_F0", "Sigma_F"):
        if hasattr(filt, name):
            names.append(name)
            values.append(_blkdiag(_as_matrix(getattr(filt, name), d), model.covariance))
    if not names:
        raise TypeError(f"{type(filt).__name__} has no load prior (P_F0 or Sigma_F) to widen")
    if hasattr(filt, "W_F"):
        names.append("W_F")
        values.append(_blkdiag(_as_matrix(filt.W_F, d), rest))
    if hasattr(filt, "F0"):
        F0 = jnp.asarray(filt.F0, dtype=float)
        F0 = jnp.full(d, F0) if F0.ndim == 0 else F0
        names.append("F0")
        values.append(jnp.concatenate([F0, jnp.zeros(model.parameter_dim)]))
    if getattr(filt, "jump_test", None) is not None:  # a jump in the load, never in the parameters
        test = filt.jump_test
        names.append("jump_test")
        values.append(type(test)(test.window, test.threshold, components=d))
    return eqx.tree_at(lambda f: tuple(getattr(f, n) for n in names), filt, tuple(values))


class EstimateParameters(AbstractTreatment):
    """The filter estimates the parameters with the load: δu from its prior
    N(0, Σ_u), constant (`random_walk` 0, the default) or a random walk of σ
    `random_walk` per step (per coordinate, or (p,) σ's; a slowly drifting rig)."""

    random_walk: float | tuple[float, ...] = eqx.field(static=True, default=0.0)

    def filter(self, filt, model):
        if not isinstance(model, UncertainModel):
            raise TypeError(f"EstimateParameters needs an UncertainModel, got {type(model).__name__}")
        p = model.parameter_dim
        sig = np.broadcast_to(np.asarray(self.random_walk, dtype=float), (p,))
        if np.any(sig < 0) or not np.all(np.isfinite(sig)):
            raise ValueError(f"EstimateParameters: random_walk must be zero or positive, got {self.random_walk!r}")
        return _widen(filt, model, jnp.diag(jnp.asarray(sig) ** 2))


class ConsiderParameters(AbstractTreatment):
    """The recursive filter (`RecursiveEKF`, `IteratedEKF`, `UnscentedKF`) considers
    the parameters: the Schmidt–Kalman update (see the module docstring); the
    `SlidingWindowMAP` its batch form, the window's estimate with the parameters at
    their mean and the consider covariance (see its `consider`)."""

    def filter(self, filt, model):
        if not isinstance(model, UncertainModel):
            raise TypeError(f"ConsiderParameters needs an UncertainModel, got {type(model).__name__}")
        if not hasattr(filt, "consider"):
            raise TypeError(f"ConsiderParameters: {type(filt).__name__} cannot consider parameters "
                            "(the recursive EKF, IEKF, UKF and the sliding window can; any filter can estimate them)")
        widened = _widen(filt, model, jnp.zeros((model.parameter_dim,) * 2))
        if "consider" in _static_fields(widened):  # a window filter's static count
            return dataclasses.replace(widened, consider=model.parameter_dim)
        return eqx.tree_at(lambda f: f.consider, widened, model.parameter_dim)


def _static_fields(module) -> set[str]:
    return {f.name for f in dataclasses.fields(module) if f.metadata.get("static", False)}
