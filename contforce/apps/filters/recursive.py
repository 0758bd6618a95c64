"""`filter = "recursive"`: the recursive EKF, with its jump test (`cf.RecursiveEKF`)."""

from ._entry import FilterEntry, prior, random_walk, sigma_mN


def _cls():
    from contforce.estimation import RecursiveEKF

    return RecursiveEKF


def _build(p, Q, model, Sigma_F, process_sigma):
    W_tau, W_F = random_walk(p, model, process_sigma)
    return _cls()(Q, W_tau, W_F, P_F0=prior(p, model.load_dim, model), jump_window=p["jump_window"],
                  jump_threshold=p["jump_threshold"])


ENTRY = FilterEntry("recursive", _cls, {"prior_force_sigma_mN": ("P_F0", sigma_mN), "jump_window": ("jump_window", int),
            "jump_threshold": ("threshold", float, "JumpTest")}, _build)
