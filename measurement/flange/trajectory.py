"""An approach's smoothed trajectory: each of the centre's coordinates and the normal's two
angles through a constant-velocity Kalman filter and Rauch-Tung-Striebel smoother, white
acceleration of the recipe's size driving it, each frame weighted by its own uncertainty.
A frame that was refused simply is not there: the smoother bridges it."""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Smoothed:
    """values (K, D) and standard uncertainties (K, D) at the frames' times (K,)."""

    times: np.ndarray
    values: np.ndarray
    sigmas: np.ndarray


def smooth(
    times: Sequence[float], values: np.ndarray, sigmas: np.ndarray, accel: np.ndarray
) -> Smoothed:
    """Smooth values (K, D) with standard uncertainties (K, D), taken at increasing times
    (K,) s, each component independently with white acceleration of spectral density
    accel (D,)^2 (units per s^2, times sqrt(s))."""
    t = np.asarray(times, dtype=np.float64)
    z, r = np.asarray(values, dtype=np.float64), np.asarray(sigmas, dtype=np.float64) ** 2
    K, D = z.shape
    q = np.asarray(accel, dtype=np.float64) ** 2
    x = np.zeros((K, D, 2))  # filtered (position, velocity) per component
    P = np.zeros((K, D, 2, 2))
    xp, Pp = np.zeros_like(x), np.zeros_like(P)
    H = np.array([1.0, 0.0])
    # a vague prior, scaled to the data (a fixed huge one would cancel out the frames' own
    # variances in double precision): positions and speeds 100 times what the frames span
    span = np.ptp(z, axis=0) + np.sqrt(r.max(axis=0))
    speed = span / max(float(np.min(np.diff(t))) if K > 1 else 1.0, 1e-9)
    for k in range(K):
        if k == 0:
            xp[k, :, 0], Pp[k] = z[0], 0.0
            Pp[k, :, 0, 0], Pp[k, :, 1, 1] = (100 * span) ** 2, (100 * speed) ** 2
        else:
            dt = t[k] - t[k - 1]
            F = np.array([[1.0, dt], [0.0, 1.0]])
            Q = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
            xp[k] = x[k - 1] @ F.T
            Pp[k] = F @ P[k - 1] @ F.T + q[:, None, None] * Q
        S = Pp[k, :, 0, 0] + r[k]
        gain = Pp[k] @ H / S[:, None]  # (D, 2)
        x[k] = xp[k] + gain * (z[k] - xp[k, :, 0])[:, None]
        P[k] = Pp[k] - np.einsum("di,dj->dij", gain, Pp[k] @ H)
    xs, Ps = x.copy(), P.copy()
    for k in range(K - 2, -1, -1):
        dt = t[k + 1] - t[k]
        F = np.array([[1.0, dt], [0.0, 1.0]])
        G = P[k] @ F.T @ np.linalg.inv(Pp[k + 1])
        xs[k] = x[k] + np.einsum("dij,dj->di", G, xs[k + 1] - xp[k + 1])
        Ps[k] = P[k] + G @ (Ps[k + 1] - Pp[k + 1]) @ np.transpose(G, (0, 2, 1))
    return Smoothed(t, xs[:, :, 0], np.sqrt(Ps[:, :, 0, 0]))
