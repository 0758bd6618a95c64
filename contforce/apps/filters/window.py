"""`filter = "window"`: the sliding-window MAP (`cf.SlidingWindowMAP`)."""

from ._entry import FilterEntry, prior, sigma_mN


def _cls():
    from contforce.estimation import SlidingWindowMAP

    return SlidingWindowMAP


def _build(p, Q, model, Sigma_F, process_sigma):
    return _cls()(Q, window=p["window"], P_F0=prior(p, model.load_dim, model), iterations=p["iterations"],
                  relinearize=p.get("relinearize"))


ENTRY = FilterEntry("window", _cls, {"prior_force_sigma_mN": ("P_F0", sigma_mN), "iterations": ("iterations", int),
            "window": ("window", int)}, _build)
