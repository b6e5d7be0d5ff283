"""Start distributions drawn for many members at once: ``vsrl.sim.start_distribution``'s
``StartBox`` / ``StartShell`` draws and ``draw_valid``'s redraw rule on stacked arrays.

Each member keeps its own generator and draws the same numbers, in the same order, as the single
environment's ``draw_valid`` on that generator: one attempt of either shape consumes six uniform
doubles (box: 3 position then 3 angle offsets; shell: distance, cos(elevation), azimuth, roll,
tilt x, tilt y), and NumPy's ``uniform(low, high)`` is ``low + (high - low) * random()``. So the
six doubles of every member's attempt are taken with ``rng.random(6)`` (one call per member and
attempt: a few microseconds, where the single draw and its visibility test cost ~0.4 ms), and
the poses and the visibility test (every point, or ``min_visible`` of them, in front of the
camera and inside the image shrunk by ``margin_px``) are computed for all members together.
Members that fail draw again; after ``max_attempts`` a StartError, as ``draw_valid``.

Poses are (R (M, 3, 3), p (M, 3)) of oMc in the paper's world frame o; angles as the single draws.
"""

from __future__ import annotations

import numpy as np

from vsrl.vision.batch_camera import exact_features

from .start_distribution import StartBox, StartError, StartShell

#: Uniform doubles one attempt of either shape consumes.
DRAWS_PER_ATTEMPT = 6


def _rpy_matrices(rpy_rad: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (the configs' convention, ``vsrl.sim.poses``) per row of
    (M, 3) roll, pitch, yaw [rad] -> (M, 3, 3)."""
    r, p, y = rpy_rad[:, 0], rpy_rad[:, 1], rpy_rad[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty((len(rpy_rad), 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def _axis_rotations(axis: int, a: np.ndarray) -> np.ndarray:
    """(M, 3, 3) rotations by angles a (M,) [rad] about x (0), y (1) or z (2)."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[:, axis, axis] = 1.0
    R[:, i, i], R[:, j, j] = c, c
    R[:, i, j], R[:, j, i] = -s, s
    return R


def _uniform(u: np.ndarray, low, high) -> np.ndarray:
    """NumPy's ``uniform(low, high)`` from its double ``u``: ``low + (high - low) u``."""
    return low + (high - low) * u


def draw_box(box: StartBox, u: np.ndarray, start_xyz: np.ndarray, start_rpy_deg: np.ndarray):
    """``StartBox.draw`` for M members from their doubles u (M, 6), around the start's position
    (3,) [m] and roll/pitch/yaw (3,) [deg] (``poses.xyz_rpy_from_pose`` of the start)."""
    dp = _uniform(u[:, 0:3], -1.0, 1.0) * np.asarray(box.position_m, float)
    dr = _uniform(u[:, 3:6], -1.0, 1.0) * np.asarray(box.rpy_deg, float)
    return _rpy_matrices(np.deg2rad(start_rpy_deg + dr)), start_xyz + dp


def draw_shell(shell: StartShell, u: np.ndarray, desired_oMc: np.ndarray, center: np.ndarray):
    """``StartShell.draw`` for M members from their doubles u (M, 6): the camera ``d`` from the
    target's centre (3,) [m], ``elevation`` off the desired optical axis (cos(elevation)
    uniform over the cap), at ``azimuth``, looking at the centre with the desired camera's x
    axis as "right", turned by ``roll`` about its optical axis and tilted about x then y."""
    d = _uniform(u[:, 0], *shell.distance_m)
    lo, hi = np.radians(shell.elevation_deg[0]), np.radians(shell.elevation_deg[1])
    elev = np.arccos(_uniform(u[:, 1], np.cos(hi), np.cos(lo)))
    azim = np.radians(_uniform(u[:, 2], *shell.azimuth_deg))
    roll = np.radians(_uniform(u[:, 3], *shell.roll_deg))
    tilt = np.radians(_uniform(u[:, 4:6], -shell.tilt_deg, shell.tilt_deg))
    R_d = desired_oMc[:3, :3]
    toward = np.stack((np.sin(elev) * np.cos(azim), np.sin(elev) * np.sin(azim), -np.cos(elev)), axis=1)
    position = center + d[:, None] * (toward @ R_d.T)
    z = (center - position) / d[:, None]
    x_ref = R_d[:, 0] - (z @ R_d[:, 0])[:, None] * z
    norm = np.linalg.norm(x_ref, axis=1)
    degenerate = norm < 1e-9  # unreachable for elevation <= 89 deg, as in the single draw
    if degenerate.any():
        alt = R_d[:, 1] - (z @ R_d[:, 1])[:, None] * z
        x_ref = np.where(degenerate[:, None], alt, x_ref)
        norm = np.linalg.norm(x_ref, axis=1)
    x = x_ref / norm[:, None]
    R_look = np.stack((x, np.cross(z, x), z), axis=2)
    R = R_look @ _axis_rotations(2, roll) @ _axis_rotations(0, tilt[:, 0]) @ _axis_rotations(1, tilt[:, 1])
    return R, position


def draw_valid(distribution, rngs: list, *, start_oMc: np.ndarray, desired_oMc: np.ndarray,
               points_o: np.ndarray, intrinsics, margin_px: float = 0.0, max_attempts: int = 100,
               min_visible: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``start_distribution.draw_valid`` for len(rngs) members, member i drawing from rngs[i]:
    (R (M, 3, 3), p (M, 3), attempts (M,)). StartError if a member finds no valid start in
    ``max_attempts`` draws (its generator has then consumed them, as the single one's)."""
    points_o = np.asarray(points_o, float)
    M = len(rngs)
    need = len(points_o) if min_visible is None else min(int(min_visible), len(points_o))
    center = points_o.mean(axis=0)
    if isinstance(distribution, StartBox):
        from .poses import xyz_rpy_from_pose

        xyz, rpy = xyz_rpy_from_pose(start_oMc)

        def draw(u):
            return draw_box(distribution, u, xyz, rpy)
    elif isinstance(distribution, StartShell):
        def draw(u):
            return draw_shell(distribution, u, desired_oMc, center)
    else:
        raise TypeError(f"not a start distribution: {distribution!r}")
    R = np.empty((M, 3, 3))
    p = np.empty((M, 3))
    attempts = np.zeros(M, dtype=np.int64)
    todo = np.arange(M)
    while len(todo):
        if attempts[todo[0]] >= max_attempts:
            raise StartError(f"no start of {distribution!r} in {max_attempts} draws sees "
                             f"{'every target point' if need == len(points_o) else f'{need} of the target points'}")
        u = np.array([rngs[m].random(DRAWS_PER_ATTEMPT) for m in todo.tolist()])
        Rt, pt = draw(u)
        attempts[todo] += 1
        _, visible, _ = exact_features(Rt, pt, points_o, intrinsics, margin_px)
        ok = visible.sum(axis=1) >= need
        R[todo[ok]], p[todo[ok]] = Rt[ok], pt[ok]
        todo = todo[~ok]
    return R, p, attempts
