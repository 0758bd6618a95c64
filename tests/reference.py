"""Independent reference solutions, written without contforce (NumPy/SciPy only)."""

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root_scalar

L = 0.242
EI = 210e9 * np.pi * (0.8e-3) ** 4 / 64


def closed_form_two_arc(tau, length=L, ei=EI):
    """Tip pose for F = 0: arc of curvature (τ1+τ2)/EI on [0, L/2), τ2/EI on (L/2, L]."""
    k1 = (tau[0] + tau[1]) / ei
    k2 = tau[1] / ei
    h = length / 2
    th1 = k1 * h
    th2 = th1 + k2 * h

    def arc(k, th0, th_end):
        if abs(k) < 1e-12:
            return h * np.cos(th0), h * np.sin(th0)
        return (np.sin(th_end) - np.sin(th0)) / k, (np.cos(th0) - np.cos(th_end)) / k

    x1, y1 = arc(k1, 0.0, th1)
    x2, y2 = arc(k2, th1, th2)
    return np.array([x1 + x2, y1 + y2, th2])


def scipy_tip_pose(tau, F, length=L, ei=EI, rtol=1e-13, atol=1e-15):
    """Shooting with solve_ivp (DOP853, tight tolerances) and a secant root find on u(0)."""
    fx, fy = F

    def rhs(s, y):
        _, _, th, u = y
        return [np.cos(th), np.sin(th), u, (fx * np.sin(th) - fy * np.cos(th)) / ei]

    def shoot(u0):
        y = solve_ivp(rhs, (0, length / 2), [0, 0, 0, u0], method="DOP853", rtol=rtol, atol=atol).y[:, -1]
        y[3] -= tau[0] / ei
        y = solve_ivp(rhs, (length / 2, length), y, method="DOP853", rtol=rtol, atol=atol).y[:, -1]
        return y

    guess = (tau[0] + tau[1]) / ei
    sol = root_scalar(lambda u0: shoot(u0)[3] - tau[1] / ei, x0=guess, x1=guess * 1.01 + 0.1,
                      method="secant", xtol=1e-14, rtol=1e-15, maxiter=100)
    assert sol.converged
    return shoot(sol.root)[:3]
