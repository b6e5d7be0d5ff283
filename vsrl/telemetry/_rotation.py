"""Rotation helpers for telemetry metrics (kept local: telemetry imports no other vsrl package)."""

from __future__ import annotations

import numpy as np


def rpy_deg_to_matrix(rpy_deg) -> np.ndarray:
    """Rotation matrix from roll/pitch/yaw in degrees, R = Rz(yaw) Ry(pitch) Rx(roll).

    rpy_deg: (3,) [deg]. Returns (3, 3).
    """
    r, p, y = np.deg2rad(np.asarray(rpy_deg, dtype=float))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def geodesic_angle_deg(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """Angle [deg] of the rotation taking r_a to r_b (both (3, 3)), in [0, 180].

    atan2 of the axis part and the trace part instead of arccos(trace): arccos loses
    about half the digits near 0, exactly where converged runs sit.
    """
    r = np.asarray(r_a, dtype=float).T @ np.asarray(r_b, dtype=float)
    sin_part = 0.5 * np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    cos_part = 0.5 * (np.trace(r) - 1.0)
    return float(np.rad2deg(np.arctan2(sin_part, cos_part)))
