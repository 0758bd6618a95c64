"""An independent reference for the spatial rod: NumPy + SciPy, world-frame internal
wrench, the balance laws written directly (n' + f + f_t = 0, m' + p' × n + l_t = 0),
`solve_ivp` (DOP853) at tight tolerance and a 6-unknown `scipy.optimize.root`."""

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root

E3 = np.array([0.0, 0.0, 1.0])


def hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def straight(x, y):
    r = np.array([x, y, 0.0])
    return lambda s: (r, np.zeros(3), np.zeros(3))


def helical(offset, phase, rate):
    def f(s):
        a = rate * s + phase
        return (offset * np.array([np.cos(a), np.sin(a), 0.0]),
                offset * rate * np.array([-np.sin(a), np.cos(a), 0.0]),
                -offset * rate**2 * np.array([np.cos(a), np.sin(a), 0.0]))
    return f


@dataclass
class RefRod:
    L: float
    Kse: np.ndarray
    Kbt: np.ndarray
    tendons: list  # (routing, end)
    kirchhoff: bool = True
    f: np.ndarray = field(default_factory=lambda: np.zeros(3))  # per unit length, world; or a function of s
    kink: bool = True
    u_star: np.ndarray = field(default_factory=lambda: np.zeros(3))  # precurvature, body frame

    def strains(self, R, n, m):
        u = self.u_star + np.linalg.solve(self.Kbt, R.T @ m)
        v = E3 if self.kirchhoff else E3 + np.linalg.solve(self.Kse, R.T @ n)
        return v, u

    def rhs(self, s, y, tau, active):
        R, n, m = y[3:12].reshape(3, 3), y[12:15], y[15:18]
        v, u = self.strains(R, n, m)
        A = np.zeros((3, 3)); G = np.zeros((3, 3)); H = np.zeros((3, 3)); a = np.zeros(3); b = np.zeros(3)
        for i in active:
            r, dr, ddr = self.tendons[i][0](s)
            pd = np.cross(u, r) + dr + v
            nn = np.linalg.norm(pd)
            Ai = -tau[i] * hat(pd) @ hat(pd) / nn**3
            ai = Ai @ (np.cross(u, pd) + np.cross(u, dr) + ddr)
            A += Ai; G += -Ai @ hat(r); H += -hat(r) @ Ai @ hat(r); a += ai; b += np.cross(r, ai)
        # Strain rates from the balance laws with the constitutive law differentiated.
        nb, mb = R.T @ n, R.T @ m
        f = self.f(s) if callable(self.f) else self.f
        fb = R.T @ f
        if self.kirchhoff:
            # m_b' = Kbt u';  m' = R(u × m_b + m_b') = -p' × n - R (H u' + b)
            # n' = -f - R (G u' + a)
            du = np.linalg.solve(self.Kbt + H, -np.cross(u, mb) - np.cross(E3, nb) - b)
            dv = np.zeros(3)
        else:
            M = np.block([[self.Kse + A, G], [G.T, self.Kbt + H]])
            rhs = np.concatenate([-np.cross(u, nb) - fb - a, -np.cross(u, mb) - np.cross(v, nb) - b])
            sol = np.linalg.solve(M, rhs)
            dv, du = sol[:3], sol[3:]
        f_t = R @ (A @ dv + G @ du + a)
        l_t = R @ (G.T @ dv + H @ du + b)
        dn = -f - f_t
        dm = -np.cross(R @ v, n) - l_t
        return np.concatenate([R @ v, (R @ hat(u)).ravel(), dn, dm])

    def direction(self, i, s, R, n, m):
        v, u = self.strains(R, n, m)
        r, dr, _ = self.tendons[i][0](s)
        pd = np.cross(u, r) + dr + v
        return r, pd / np.linalg.norm(pd)

    def shoot(self, x0, tau, F, M, points=(), rtol=1e-10, atol=1e-12):
        ends = [self.L if e is None else e for _, e in self.tendons]
        cuts = sorted({*ends, *[s for s, _ in points], self.L})
        y = np.concatenate([np.zeros(3), np.eye(3).ravel(), x0[:3], x0[3:]])
        start = 0.0
        self.cut_positions = {}
        for c in cuts:
            active = [i for i, e in enumerate(ends) if e >= c - 1e-12]
            sol = solve_ivp(self.rhs, (start, c), y, method="DOP853", rtol=rtol, atol=atol, args=(tau, active))
            y = sol.y[:, -1].copy()
            p, R, n, m = y[:3], y[3:12].reshape(3, 3), y[12:15], y[15:18]
            self.cut_positions[c] = p.copy()
            n, m = n.copy(), m.copy()
            ending = [i for i in active if abs(ends[i] - c) < 1e-12]
            cont = [i for i in active if i not in ending]
            for k in ending:
                r, t = self.direction(k, c, R, y[12:15], y[15:18])
                P = -tau[k] * (R @ t)
                n -= P; m -= np.cross(R @ r, P)
            for s, P in points:
                if abs(s - c) < 1e-12:
                    n -= P
            if abs(c - self.L) < 1e-12:
                n -= F; m -= M
            elif self.kink and cont:
                before = [self.direction(i, c, R, y[12:15], y[15:18]) for i in cont]
                n1, m1 = n.copy(), m.copy()

                def g(w):
                    kn = np.zeros(3); km = np.zeros(3)
                    for i, (r, tm) in zip(cont, before):
                        _, tp = self.direction(i, c, R, w[:3], w[3:])
                        K = tau[i] * R @ (tp - tm)
                        kn += K; km += np.cross(R @ r, K)
                    return w - np.concatenate([n1, m1]) + np.concatenate([kn, km])

                w = root(g, np.concatenate([n1, m1]), method="hybr", tol=1e-15).x
                n, m = w[:3], w[3:]
            y = np.concatenate([p, R.ravel(), n, m])
            start = c
        return y

    def solve(self, tau, F=np.zeros(3), M=np.zeros(3), points=(), guess=None):
        tau = np.asarray(tau, float)
        if guess is None:
            guess = np.zeros(6)
            for i, (rt, _) in enumerate(self.tendons):
                r, dr, _ = rt(0.0)
                t = (dr + E3) / np.linalg.norm(dr + E3)
                guess[:3] -= tau[i] * t
                guess[3:] -= tau[i] * np.cross(r, t)
        sol = root(lambda x: self.shoot(x, tau, F, M, points)[12:], guess, method="hybr", tol=1e-14)
        y = self.shoot(sol.x, tau, F, M, points)
        assert np.abs(y[12:]).max() < 1e-9, (sol.message, y[12:])
        return y[:3], y[3:12].reshape(3, 3), sol.x
