"""`[uncertainty]`: the robot's uncertain parameters in a sweep or an estimate, and a
case's `parameters` key, what its filter does with them (`nominal`: ignore them,
`estimate`: estimate them with the load, `consider`: the Schmidt–Kalman filter). In a
sweep the truth is simulated with each parameter at its `truth` (a mismatch study)."""

from __future__ import annotations

import dataclasses

from ._config import ConfigError, reject_unknown, table
from ._parameters import parameter, parse_parameter_tables, truth_coordinates

#: The case key's values.
TREATMENTS = ("nominal", "estimate", "consider")
#: The filters that can consider parameters (the recursive ones).
CONSIDERING = ("recursive", "iterated", "unscented", "window")

UNCERTAINTY_KEYS = {
    "parameters": (list, None, "[[uncertainty.parameters]] tables, each with a kind (those of "
                   "[[calibration.parameters]] but sensor_frame) and, in a sweep, the parameter's truth"),
}

#: The case keys this adds.
CASE_KEYS = {
    "parameters": (str, "nominal", "what the filter does with the [uncertainty] parameters: nominal (ignores "
                   "them: the model at their prior mean), estimate (estimates them with the load), consider "
                   "(recursive, iterated, unscented, window: the Schmidt–Kalman filter, or its batch form, "
                   "carries their uncertainty)"),
    "parameter_walk": (float, 0.0, "with parameters = estimate: the parameters' random walk σ per step (in their "
                       "coordinates: relative for a scale, rad for an angle); 0 = constant"),
}


def parse_uncertainty(raw, model, *, truth: bool) -> tuple[dict, ...]:
    """The validated `[uncertainty]` table's parameter tables (empty without one)."""
    if raw is None:
        return ()
    raw = table("uncertainty", raw)
    reject_unknown("uncertainty", raw, UNCERTAINTY_KEYS)
    return tuple(parse_parameter_tables("uncertainty.parameters", raw.get("parameters"), model, truth=truth))


def check_treatment(where: str, params: dict, uncertainty) -> None:
    """A case's `parameters` against the config: estimate/consider need
    `[uncertainty]`, consider a recursive filter."""
    t = params.get("parameters", "nominal")
    if t not in TREATMENTS:
        raise ConfigError(f"{where}: parameters must be one of {', '.join(TREATMENTS)}, got {t!r}")
    if t != "nominal" and not uncertainty:
        raise ConfigError(f"{where}: parameters = {t!r} needs an [uncertainty] table listing the parameters")
    if t == "consider" and params["filter"] not in CONSIDERING:
        raise ConfigError(f"{where}: parameters = 'consider' needs a recursive filter ({', '.join(CONSIDERING)}); "
                          f"the {params['filter']!r} filter can estimate them (parameters = 'estimate')")
    if params.get("parameter_walk", 0.0) < 0:
        raise ConfigError(f"{where}: parameter_walk must be zero or positive, got {params['parameter_walk']!r}")


@dataclasses.dataclass(frozen=True)
class UncertainModels:
    """The models of a config with `[uncertainty]`: `truth` simulates (the parameters at
    their truth), `nominal` is the filter's belief (at their prior mean, load F),
    `uncertain` the `cf.calibration.UncertainModel` (load [F; δu]), `truth_u` the
    parameters' coordinates in the truth. Without
    `[uncertainty]` all three are the robot (`uncertain` None)."""

    truth: object
    nominal: object
    uncertain: object | None
    truth_u: object = None  # the parameters' coordinates in the truth

    def for_treatment(self, treatment: str):
        """The model a case's filter runs on."""
        return self.nominal if treatment == "nominal" else self.uncertain


def uncertain_models(model, uncertainty) -> UncertainModels:
    """Built once per config (a case's models share one compiled program); `model` a
    robot or a calibrated rig (`cf.calibration.SetupModel`)."""
    if not uncertainty:
        return UncertainModels(model, model, None)
    import jax.numpy as jnp

    from contforce import calibration as cal

    setup = model.setup if isinstance(model, cal.SetupModel) else cal.Setup(model)  # a calibrated rig's
    um = cal.UncertainModel(setup, [parameter(v, setup.model) for v in uncertainty])
    u = jnp.asarray([c for v in uncertainty for c in truth_coordinates(v)])
    truth = cal.SetupModel(cal.setup_at(um.setup, um.parameters, u))
    return UncertainModels(truth, um.nominal(), um, u)


def treated_filter(filt, params: dict, models: UncertainModels):
    """`filt` (built for the nominal model) made to treat the parameters as the case says."""
    from contforce import calibration as cal

    t = params.get("parameters", "nominal")
    if t == "estimate":
        return cal.EstimateParameters(params.get("parameter_walk", 0.0)).filter(filt, models.uncertain)
    if t == "consider":
        return cal.ConsiderParameters().filter(filt, models.uncertain)
    return filt
