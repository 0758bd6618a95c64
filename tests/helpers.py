"""Shared by the tests."""

#: Trials per compiled call in every Monte Carlo of the tests (`device_batch`): one
#: width, so a filter is compiled once per scenario length whatever the trial count,
#: and the numbers do not depend on how many trials a test asks for.
DEVICE_BATCH = 8


def exact_kalman(J, C, h0, Q, W_tau, W_F, P_F0, zs, tau0_scale=100.0):
    """The Kalman filter of the random-walk model on x = [τ, F] of a linear model
    z = h0 + [J C; I 0] x + v, v ~ N(0, Q), written out with NumPy: the reference for
    the recursive filters. The τ prior is centred on the first τ measurement with
    covariance `tau0_scale`·Q_ττ, the force prior is N(0, P_F0). Returns the force
    mean and covariance after every step."""
    import numpy as np

    n, d = J.shape[1], C.shape[1]
    H = np.block([[J, C], [np.eye(n), np.zeros((n, d))]])
    x = np.concatenate([zs[0, -n:], np.zeros(d)])
    P = np.zeros((n + d, n + d))
    P[:n, :n] = tau0_scale * Q[-n:, -n:]
    P[n:, n:] = P_F0
    W = np.zeros((n + d, n + d))
    W[:n, :n], W[n:, n:] = W_tau, W_F
    out = []
    for t, z in enumerate(zs):
        if t > 0:
            P = P + W
        S = H @ P @ H.T + Q
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (z - h0 - H @ x)
        P = (np.eye(n + d) - K @ H) @ P
        out.append((x[n:].copy(), P[n:, n:].copy()))
    return out
