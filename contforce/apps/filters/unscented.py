"""`filter = "unscented"`: the unscented Kalman filter (`cf.UnscentedKF`)."""

from ._entry import FilterEntry, prior, random_walk, sigma_mN


def _cls():
    from contforce.estimation import UnscentedKF

    return UnscentedKF


def _build(p, Q, model, Sigma_F, process_sigma):
    W_tau, W_F = random_walk(p, model, process_sigma)
    return _cls()(Q, W_tau, W_F, P_F0=prior(p, model.load_dim, model))


ENTRY = FilterEntry("unscented", _cls, {"prior_force_sigma_mN": ("P_F0", sigma_mN)}, _build)
