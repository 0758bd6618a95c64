"""`filter = "paper"`: the paper's EKF (`cf.PaperEKF`)."""

from ._entry import FilterEntry, MN


def _cls():
    from contforce.estimation import PaperEKF

    return PaperEKF


def _build(p, Q, model, Sigma_F, process_sigma):
    import jax.numpy as jnp

    S = jnp.asarray(Sigma_F) if Sigma_F is not None else jnp.eye(model.load_dim) * p["Sigma_F_mN2"] * MN**2
    return _cls()(Q, S)


ENTRY = FilterEntry("paper", _cls, {}, _build)
