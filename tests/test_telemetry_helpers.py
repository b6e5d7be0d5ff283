"""Synthetic episode data shared by the telemetry tests (not a test module itself: no test_ functions)."""

from __future__ import annotations

import numpy as np

W, H = 640, 480
FU = FV = 800.0
U0, V0 = 320.0, 240.0
DESIRED_UV = np.array([[270.0, 190.0], [370.0, 190.0], [370.0, 290.0], [270.0, 290.0]])
AREAS = [("area 1", (260.0, 180.0, 280.0, 200.0)), ("area 2", (240.0, 160.0, 300.0, 220.0))]

_VV, _UU = np.mgrid[0:H, 0:W]


def feature_uv(k: int, n: int) -> np.ndarray:
    """(4, 2) [px]: the four points shrinking from a rotated, offset square onto DESIRED_UV."""
    s = 1.0 - k / max(n - 1, 1)
    angle = 0.6 * s
    c, si = np.cos(angle), np.sin(angle)
    centre = np.array([320.0, 240.0]) + s * np.array([120.0, 80.0])
    rel = (DESIRED_UV - [320.0, 240.0]) * (1.0 + 0.5 * s)
    return centre + rel @ np.array([[c, si], [-si, c]])


def synthetic_image(uv: np.ndarray, k: int) -> np.ndarray:
    """(H, W, 3) uint8 like the simulator's: white background, black discs, a grey arm polygon."""
    img = np.full((H, W, 3), 255, np.uint8)
    # arm: a grey slanted bar entering from the bottom right, moving a little with k
    u_edge = 420 + 40 * np.sin(0.05 * k) + 0.6 * (H - _VV)
    arm = (_UU > u_edge) & (_UU < u_edge + 90) & (_VV > 300)
    img[arm] = (120, 120, 125)
    for u, v in uv:
        disc = (_UU - u) ** 2 + (_VV - v) ** 2 < 14.0**2
        img[disc] = 0
    return img


def link_positions(k: int) -> np.ndarray:
    """(7, 3) [m] a plausible UR5 joint-origin chain."""
    a = 0.01 * k
    return np.array(
        [[0, 0, 0], [0, 0, 0.089], [0.425 * np.cos(a), 0, 0.089 + 0.425 * np.sin(a)],
         [0.6, 0.1, 0.5], [0.6, 0.2, 0.5], [0.6, 0.2, 0.4], [0.6, 0.28, 0.4]]
    )


def wMc(k: int) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down
    m[:3, 3] = [0.6, 0.28 - 0.001 * k, 0.4]
    return m
