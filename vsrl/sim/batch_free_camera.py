"""N free-flying cameras at once: the SE(3) exponential map of ``vsrl.sim.plants.FreeCameraPlant``
on stacked arrays.

The single plant moves its camera by ``M <- M exp(dt [v; w])`` (Pinocchio's ``exp6``), the twist
``[vx vy vz wx wy wz]`` [m/s, rad/s] in the camera's optical frame held over one control period
``dt`` = ``scene.control_dt`` [s]; MuJoCo's sub-steps move nothing more (the task advances only
the clock for a kinematic scene). Here the same map for N poses, given as rotations ``R``
(N, 3, 3) and positions ``p`` (N, 3) of the optical frame in one fixed frame (the paper's world
frame o: ``oMc = oMw wMc``, and right-multiplying by ``exp`` commutes with the fixed ``oMw``).

For a twist ``xi = dt [v; w]`` with ``theta = |dt w|``, ``W = [dt w]x``:

    exp(xi) = (dR, dp),   dR = I + A W + B W^2,   dp = (I + B W + C W^2) dt v

    A = sin(theta) / theta,  B = (1 - cos(theta)) / theta^2,  C = (theta - sin(theta)) / theta^3

(Rodrigues' formula and SE(3)'s left Jacobian, e.g. Barfoot, *State Estimation for Robotics*,
Eq 7.86), with ``B = 2 sin^2(theta/2) / theta^2`` (no cancellation) and the three series (to
theta^4) below ``theta = 1e-2``, where C's closed form cancels. The pose becomes ``(R dR, p + R dp)``. The single plant re-projects its rotation
on SO(3) through MuJoCo's unit quaternion each iteration; that changes a pose by rounding only
(~1e-16 per iteration), so it is not repeated here.
"""

from __future__ import annotations

import numpy as np

#: Below this rotation angle [rad] A, B and C are evaluated from their series (C's closed form
#: cancels; the series' next terms are below 1e-20 there).
_SERIES_BELOW = 1e-2


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (np.cross's wrapper costs more than this)."""
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    return np.stack((ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx), axis=1)


def se3_exp(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SE(3) exponential of N twists: ``xi`` (N, 6) = [translation part (m), rotation vector
    (rad)] -> (dR (N, 3, 3), dp (N, 3) [m]) (module docstring)."""
    xi = np.asarray(xi, dtype=float)
    u, w = xi[:, :3], xi[:, 3:]
    theta2 = np.einsum("ij,ij->i", w, w)
    theta = np.sqrt(theta2)
    small = theta < _SERIES_BELOW
    t = np.where(small, 1.0, theta)  # no 0 / 0; the series take those members
    sin_t, sin_h = np.sin(t), np.sin(0.5 * t)
    A = np.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, sin_t / t)
    B = np.where(small, 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0, 2.0 * (sin_h / t) ** 2)
    C = np.where(small, 1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0, (t - sin_t) / (t * t * t))
    # dR = I + A W + B (w w^T - theta^2 I)  (W^2 = w w^T - theta^2 I).
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    diag = 1.0 - B * theta2
    dR = np.empty((len(xi), 3, 3))
    dR[:, 0, 0] = diag + B * wx * wx
    dR[:, 1, 1] = diag + B * wy * wy
    dR[:, 2, 2] = diag + B * wz * wz
    Bxy, Bxz, Byz = B * wx * wy, B * wx * wz, B * wy * wz
    Ax, Ay, Az = A * wx, A * wy, A * wz
    dR[:, 0, 1] = Bxy - Az
    dR[:, 1, 0] = Bxy + Az
    dR[:, 0, 2] = Bxz + Ay
    dR[:, 2, 0] = Bxz - Ay
    dR[:, 1, 2] = Byz - Ax
    dR[:, 2, 1] = Byz + Ax
    # dp = u + B (w x u) + C (w x (w x u)),  w x (w x u) = w (w . u) - theta^2 u.
    wu = np.einsum("ij,ij->i", w, u)
    dp = u + B[:, None] * _cross(w, u) + C[:, None] * (w * wu[:, None] - theta2[:, None] * u)
    return dR, dp


def integrate(R: np.ndarray, p: np.ndarray, twist: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses after holding ``twist`` (N, 6) [m/s, rad/s, optical frame] for ``dt`` [s]:
    ``M exp(dt twist)`` for M = (R (N, 3, 3), p (N, 3)); new arrays (R', p')."""
    dR, dp = se3_exp(np.asarray(twist, dtype=float) * dt)
    return R @ dR, p + np.einsum("nij,nj->ni", R, dp)
