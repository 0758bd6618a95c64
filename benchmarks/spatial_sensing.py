"""Which loads can the spatial robot's sensors resolve? The Cramér–Rao bound of one
measurement (the mean of 10) at the disc-load tensions [1.0, 0.3, 0.2, 0.3] N
on the default robot, per load component, for the tip-pose sensor (1 mm, 1°) and the
shape sensor (K evenly spaced discs at 0.5 mm, with and without the tip orientation),
the tensions measured at 0.125 N in each; for the tip force (3) and the tip wrench (6).
`cf.sensable_directions` on the spatial model: a component with an enormous σ is one the
sensor cannot resolve.

    python benchmarks/spatial_sensing.py
"""

import jax.numpy as jnp
import numpy as np

import contforce as cf


def sigmas(model, K=None):
    parts = []
    if model.sensor.name == "tip-pose":
        parts.append(np.full(3, 1e-3))
    else:
        parts.append(np.full(3 * K, 0.5e-3))
    if model.sensor_orientation:
        parts.append(np.full(3, np.radians(1.0)))
    parts.append(np.full(model.num_actuators, 0.125))
    return np.concatenate(parts) / np.sqrt(10)


def main():
    tau = jnp.array([1.0, 0.3, 0.2, 0.3])
    robot = cf.SpatialTendonRobot()
    sensors = [("tip pose (position, orientation)", robot, None),
               ("tip position only", robot.measuring("tip-pose", orientation=False), None)]
    for K in (1, 2, 3, 5, 10):
        sensors.append((f"shape, {K} disc(s)", robot.measuring("shape", at=robot.disc_positions(K)), K))
    sensors.append(("shape, 10 discs + tip orientation",
                    robot.measuring("shape", at=robot.disc_positions(10), orientation=True), 10))
    print("σ per component of the one-measurement Cramér–Rao bound (mean of 10), forces in mN, moments in mN·m")
    print("| sensor | load | σ Fx | σ Fy | σ Fz | σ Mx | σ My | σ Mz | worst force direction (x, y, z) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, model, K in sensors:
        for load in ("force", "wrench"):
            m = model.estimating(load)
            d = cf.sensable_directions(m, tau, jnp.zeros(m.load_dim), sigmas(m, K))
            B = np.asarray(d.directions) @ np.diag(np.asarray(d.sigma) ** 2) @ np.asarray(d.directions).T
            sd = np.sqrt(np.clip(np.diag(B), 0, None)) * 1e3
            cells = [f"{v:.3g}" if v < 1e5 else "∞" for v in sd]
            cells += [""] * (6 - len(cells))
            worst = ""
            if load == "force":
                w = np.asarray(d.directions)[:, -1]
                worst = "(" + ", ".join(f"{x:+.2f}" for x in w * np.sign(w[np.argmax(np.abs(w))])) + ")"
            print(f"| {label} | {load} | " + " | ".join(cells) + f" | {worst} |", flush=True)


if __name__ == "__main__":
    main()
