"""`filter = "iterated"`: the iterated EKF (`cf.IteratedEKF`)."""

from ._entry import FilterEntry, prior, random_walk, sigma_mN


def _cls():
    from contforce.estimation import IteratedEKF

    return IteratedEKF


def _build(p, Q, model, Sigma_F, process_sigma):
    W_tau, W_F = random_walk(p, model, process_sigma)
    return _cls()(Q, W_tau, W_F, P_F0=prior(p, model.load_dim, model), iterations=p["iterations"])


ENTRY = FilterEntry("iterated", _cls, {"prior_force_sigma_mN": ("P_F0", sigma_mN), "iterations": ("iterations", int)}, _build)
