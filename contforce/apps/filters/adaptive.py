"""`filter = "adaptive"`: the change-point adaptive window MAP (`cf.AdaptiveWindowMAP`)."""

from ._entry import FilterEntry, prior, sigma_mN


def _cls():
    from contforce.estimation import AdaptiveWindowMAP

    return AdaptiveWindowMAP


def _build(p, Q, model, Sigma_F, process_sigma):
    return _cls()(Q, max_window=p["window"], threshold=p["change_threshold"], P_F0=prior(p, model.load_dim, model),
                  iterations=p["iterations"], relinearize=p.get("relinearize"))


ENTRY = FilterEntry("adaptive", _cls, {"prior_force_sigma_mN": ("P_F0", sigma_mN), "iterations": ("iterations", int),
            "window": ("max_window", int), "change_threshold": ("threshold", float)}, _build)
