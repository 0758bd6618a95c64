"""`[robot] model = "planar"` (the default): how the commands build and measure the
paper's planar robot; its keys, sensors and scenarios."""

from __future__ import annotations

import math

import numpy as np

from .._registry import ModelEntry, signature_defaults

MNM = 1e-3

STABILITY_MEANING = ("check every equilibrium's elastic stability (the conjugate-point test): a solve past a "
                     "buckling load is a failed step, counted with the solver failures")


def _draw_planar_bound(robot, tau, F, B, scale, label):
    """`contforce sensors`' directions picture: the backbone and the force bound B
    (N²) as an ellipse at the tip, `scale` mm per mN."""
    import matplotlib.pyplot as plt

    from contforce import plot as cfp

    fig, ax = plt.subplots(figsize=(5.5, 5), layout="constrained")
    cfp.plot_robot(ax, robot, tau, F, label="backbone")
    p = cfp.backbone(robot, tau, F)[-1]
    cfp.plot_ellipse(ax, np.asarray(B) * scale**2, center=p, color=cfp.FORCE_COLOR, label=label)
    ax.legend(loc="lower left")
    return fig, ax


def _log_limits(robot) -> dict:
    """What a log of the planar robot can plausibly hold (SI): the tip within 1.5 robot
    lengths of the base, the angle within two turns, and tendon moments that would bend
    the unloaded rod through at most two full turns (4π EI / L)."""
    L, EI = float(robot.length), float(robot.EI)
    tau_max = 4 * math.pi * EI / L
    return {"x": (1.5 * L, "a log in mm? positions are in m"), "y": (1.5 * L, "a log in mm? positions are in m"),
            "theta": (4 * math.pi, "a log in degrees? angles are in rad"),
            **{name: (tau_max, "a log in mN m? tendon moments are in N m") for name in robot.actuator_names}}


def planar_entry() -> ModelEntry:
    from contforce.numerics import ConjugatePointTest
    from contforce.planar import PlanarTendonRobot, paper_test1, paper_test2

    keys = signature_defaults(PlanarTendonRobot, {
        "length": (float, "backbone length (m)"),
        "diameter": (float, "backbone diameter (m)"),
        "youngs_modulus": (float, "Young's modulus (Pa)"),
        "tendon_terminations": (list, "arc lengths where the tendons end (m); default L/2, L"),
    })
    keys["check_stability"] = (bool, False, STABILITY_MEANING)

    def build(values):
        from contforce.planar import ShootingSolver

        kwargs = dict(values)
        if kwargs.pop("check_stability", False):
            kwargs["solver"] = ShootingSolver(stability=ConjugatePointTest())
        if "tendon_terminations" in kwargs:
            kwargs["tendon_terminations"] = tuple(kwargs["tendon_terminations"])
        return PlanarTendonRobot(**kwargs)

    def sigmas(v, model):
        return np.array([v["position_sigma_mm"] * 1e-3] * 2 + [math.radians(v["angle_sigma_deg"])]
                        + [v["tau_sigma_mNm"] * MNM] * model.num_actuators)

    return ModelEntry(
        name="planar", build=build, keys=keys,
        sensor_keys={
            "position_sigma_mm": (float, 1.0, "tip-position sensor σ per axis (mm)"),
            "angle_sigma_deg": (float, 1.0, "tip-angle sensor σ (deg)"),
            "tau_sigma_mNm": (float, 1.0, "actuator-moment sensor σ per tendon (mN m)"),
        },
        sensor_sigmas=sigmas,
        scenarios={"test1": lambda model: paper_test1(), "test2": lambda model: paper_test2()},
        study=dict(actuation=("tau", "mNm", MNM), configuration=[12.0, 6.0], grid=([-15.0, 15.0], [-15.0, 15.0]),
                   grid_points=31, allocation=[[12.0, 6.0], [6.0, 3.0], [-6.0, -3.0], [-12.0, -6.0]],
                   mc_scenario="test2", draw=_draw_planar_bound),
        log_limits=_log_limits,
    )
