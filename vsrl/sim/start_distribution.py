"""Start distributions: where an episode's camera begins, drawn around a nominal pose.

Two shapes, both drawn from a generator the caller owns (the environment's own seed stream):

* :class:`StartBox`: a uniform box around the task's start pose: position offsets in
  ``[-position_m, +position_m]`` (per axis, metres, frame o) and roll/pitch/yaw offsets in
  ``[-rpy_deg, +rpy_deg]`` (degrees, added to the start's roll/pitch/yaw).
* :class:`StartShell`: a CNS-style shell around the target (after Yu et al.'s CNS benchmark,
  hhcaz/CNS: cameras on a sphere cap around the target, looking at it, turned about the
  optical axis and slightly tilted). The camera sits at ``distance_m`` from the target's
  centre, ``elevation_deg`` away from the desired optical axis (0 = straight in front of the
  target, as the desired pose is; uniform over the area of that cap of the sphere, as CNS
  draws it), at an azimuth uniform in ``azimuth_deg``; it looks at the
  centre, is turned about its optical axis by ``roll_deg``, then tilted about its own x and y
  axes by up to ``tilt_deg``.

A drawn start can be impossible (a target point behind the camera, or outside the image). The
rule, :func:`draw_valid`: draw again, up to ``max_attempts`` draws, keeping the first start
whose every target point (or at least ``min_visible`` of them, for start sets such as Table 2's
where some points begin out of view on purpose) lies in front of the camera and inside the
image shrunk by ``margin_px``, and that the caller's ``accept`` takes (the arm: its IK reaches
it); if none does, ``StartError``. Poses are 4x4 ``oMc`` arrays (the optical frame in
the paper's world frame o), as everywhere in vsrl.sim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Union

import numpy as np

from vsrl.sim import poses
from vsrl.util import checks as _checks


#: Unit doubles one attempt of either shape consumes (the batched draw, vsrl.sim.batch_start,
#: takes them with one ``rng.random(6)`` per member and attempt, as the single draw does).
DRAWS_PER_ATTEMPT = 6


class StartError(RuntimeError):
    """No valid start in ``max_attempts`` draws."""


def _nonneg3(name: str, value) -> None:
    if len(value) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) and x >= 0
                                  for x in value):
        raise _checks.SettingError(name, value, "must be three finite numbers >= 0")


def _range(name: str, value, lo: float, hi: float) -> None:
    if (len(value) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in value)
            or not lo <= value[0] <= value[1] <= hi):
        raise _checks.SettingError(name, value, f"must be [low, high] with {lo:g} <= low <= high <= {hi:g}")


@dataclass(frozen=True)
class StartBox:
    """Uniform box around the start pose: half-widths per axis, position [m] in frame o and
    roll/pitch/yaw [deg] (zeros = the start pose itself). The defaults are the controller
    bench's "near" starts: +-5 cm and +-5 deg."""

    position_m: tuple[float, float, float] = (0.05, 0.05, 0.05)
    rpy_deg: tuple[float, float, float] = (5.0, 5.0, 5.0)

    def __post_init__(self):
        _nonneg3("position_m", self.position_m)
        _nonneg3("rpy_deg", self.rpy_deg)

    def poses(self, u: np.ndarray, start_xyz: np.ndarray, start_rpy_deg: np.ndarray):
        """(R (M, 3, 3), p (M, 3)) of M draws from their unit doubles u (M, 6) (3 position then
        3 angle offsets), around the start's position (3,) [m] and roll/pitch/yaw (3,) [deg]."""
        dp = _uniform(u[:, 0:3], -1.0, 1.0) * np.asarray(self.position_m, float)
        dr = _uniform(u[:, 3:6], -1.0, 1.0) * np.asarray(self.rpy_deg, float)
        return _rpy_matrices(np.deg2rad(start_rpy_deg + dr)), start_xyz + dp

    def draw(self, rng: np.random.Generator, start_oMc: np.ndarray, **_) -> np.ndarray:
        """oMc (4, 4): the start moved by one uniform draw (``DRAWS_PER_ATTEMPT`` doubles)."""
        xyz, rpy = poses.xyz_rpy_from_pose(start_oMc)
        R, p = self.poses(rng.random((1, DRAWS_PER_ATTEMPT)), xyz, rpy)
        return poses.make_pose(R[0], p[0])


@dataclass(frozen=True)
class StartShell:
    """CNS-style shell around the target (module docstring); ranges are [low, high]."""

    distance_m: tuple[float, float] = (0.4, 0.8)
    elevation_deg: tuple[float, float] = (0.0, 30.0)
    azimuth_deg: tuple[float, float] = (-180.0, 180.0)
    roll_deg: tuple[float, float] = (-45.0, 45.0)
    tilt_deg: float = 5.0

    def __post_init__(self):
        _range("distance_m", self.distance_m, 1e-3, 100.0)
        _range("elevation_deg", self.elevation_deg, 0.0, 89.0)
        _range("azimuth_deg", self.azimuth_deg, -360.0, 360.0)
        _range("roll_deg", self.roll_deg, -180.0, 180.0)
        if not (isinstance(self.tilt_deg, (int, float)) and 0.0 <= self.tilt_deg <= 45.0):
            raise _checks.SettingError("tilt_deg", self.tilt_deg, "must be in [0, 45]")

    def poses(self, u: np.ndarray, desired_oMc: np.ndarray, center: np.ndarray):
        """(R (M, 3, 3), p (M, 3)) of M draws from their unit doubles u (M, 6): the camera
        ``d`` from the target's centre (3,) [m], ``elevation`` off the desired optical axis
        (cos(elevation) uniform: uniform over the cap's area, as CNS samples it; an angle drawn
        uniformly would crowd the starts near the axis), at ``azimuth``, looking at the centre
        with the desired camera's x axis as "right", turned by ``roll`` about its optical axis
        and tilted about x then y."""
        d = _uniform(u[:, 0], *self.distance_m)
        lo, hi = np.radians(self.elevation_deg[0]), np.radians(self.elevation_deg[1])
        elev = np.arccos(_uniform(u[:, 1], np.cos(hi), np.cos(lo)))
        azim = np.radians(_uniform(u[:, 2], *self.azimuth_deg))
        roll = np.radians(_uniform(u[:, 3], *self.roll_deg))
        tilt = np.radians(_uniform(u[:, 4:6], -self.tilt_deg, self.tilt_deg))
        R_d = desired_oMc[:3, :3]
        # In the desired camera's axes the direction from the target to the camera is -z,
        # swung by the elevation towards the azimuth's direction in the image plane.
        toward = np.stack((np.sin(elev) * np.cos(azim), np.sin(elev) * np.sin(azim), -np.cos(elev)), axis=1)
        position = center + d[:, None] * (toward @ R_d.T)
        z = (center - position) / d[:, None]  # optical axis onto the centre
        # The desired camera's x axis, projected off z, is the reference "right" (elevation
        # <= 89 deg keeps it from vanishing).
        x_ref = R_d[:, 0] - (z @ R_d[:, 0])[:, None] * z
        x = x_ref / np.linalg.norm(x_ref, axis=1)[:, None]
        R_look = np.stack((x, np.cross(z, x), z), axis=2)
        R = R_look @ _axis_rotations(2, roll) @ _axis_rotations(0, tilt[:, 0]) @ _axis_rotations(1, tilt[:, 1])
        return R, position

    def draw(self, rng: np.random.Generator, desired_oMc: np.ndarray,
             target_center_o: np.ndarray, **_) -> np.ndarray:
        """oMc (4, 4) of one draw (``DRAWS_PER_ATTEMPT`` doubles: distance, cos(elevation),
        azimuth, roll, tilt x, tilt y) around ``target_center_o`` (3,) [m], seen from
        ``desired_oMc``'s side."""
        R, p = self.poses(rng.random((1, DRAWS_PER_ATTEMPT)), desired_oMc,
                          np.asarray(target_center_o, float))
        return poses.make_pose(R[0], p[0])


StartDistribution = Union[StartBox, StartShell]


def _uniform(u: np.ndarray, low, high) -> np.ndarray:
    """NumPy's ``uniform(low, high)`` from its unit double ``u``: ``low + (high - low) u``."""
    return low + (high - low) * u


def _rpy_matrices(rpy_rad: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (the configs' convention, ``vsrl.sim.poses``) per row of
    (M, 3) roll, pitch, yaw [rad] -> (M, 3, 3)."""
    r, p, y = rpy_rad[:, 0], rpy_rad[:, 1], rpy_rad[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty((len(rpy_rad), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sp, cp * sr, cp * cr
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


def points_in_view(oMc: np.ndarray, points_o: np.ndarray, intrinsics, margin_px: float) -> int:
    """How many of the target points (N, 3) in frame o lie in front of the camera at oMc and
    inside the image shrunk by ``margin_px`` (``Intrinsics.in_front_and_inside``)."""
    cMo = poses.inverse(oMc)
    P_c = np.asarray(points_o, float) @ cMo[:3, :3].T + cMo[:3, 3]
    return int(np.count_nonzero(intrinsics.in_front_and_inside(P_c, margin_px)))


def sees_every_point(oMc: np.ndarray, points_o: np.ndarray, intrinsics, margin_px: float) -> bool:
    """Every target point (N, 3) in frame o lies in front of the camera at oMc and inside the
    image shrunk by ``margin_px``."""
    return points_in_view(oMc, points_o, intrinsics, margin_px) == len(points_o)


def draw_valid(distribution: StartDistribution, rng: np.random.Generator, *, start_oMc: np.ndarray,
               desired_oMc: np.ndarray, points_o: np.ndarray, intrinsics, margin_px: float = 0.0,
               max_attempts: int = 100, min_visible: int | None = None,
               accept: Callable[[np.ndarray], bool] | None = None) -> tuple[np.ndarray, int]:
    """(oMc (4, 4), attempts): the first draw that sees every target point of ``points_o``
    (N, 3) [m, frame o] (at least ``min_visible`` of them, when given) in front of the camera
    and inside the image shrunk by ``margin_px`` [px], and that ``accept`` (e.g. an arm's
    reachability) takes; StartError after ``max_attempts`` draws. ``attempts`` counts every
    draw, the refused ones included; ``accept`` is only asked about draws that see enough."""
    points_o = np.asarray(points_o, float)
    need = len(points_o) if min_visible is None else min(int(min_visible), len(points_o))
    center = points_o.mean(axis=0)
    for attempt in range(1, max_attempts + 1):
        oMc = distribution.draw(rng, start_oMc=start_oMc, desired_oMc=desired_oMc,
                                target_center_o=center)
        if (points_in_view(oMc, points_o, intrinsics, margin_px) >= need
                and (accept is None or accept(oMc))):
            return oMc, attempt
    what = "every target point" if need == len(points_o) else f"{need} of the target points"
    raise StartError(f"no start of {distribution!r} in {max_attempts} draws sees {what}"
                     f"{' and is accepted' if accept else ''}")
