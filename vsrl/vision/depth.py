"""Depth estimation for the interaction matrix (Eq 12 needs Z of every point).

Modes: ``"true"`` (the simulator's depths), ``"pnp"`` (camera pose from the visible
points, as the paper did with its four points), ``"constant"``. The paper's modelling
error multiplies the estimate: ``Z_hat = factor * Z`` (k = 3 and k = 0.3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from vsrl.util import checks as _checks

from .camera import Intrinsics

MODES = ("true", "pnp", "constant")

#: Relative spread below which object points count as coplanar (IPPE applies).
_PLANAR_TOL = 1e-9


def _is_coplanar(P: np.ndarray) -> bool:
    centred = P - P.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return sv[0] == 0 or sv[2] <= _PLANAR_TOL * sv[0]


class _PnPCache:
    """Per-call constants of ``pose_from_points`` for a fixed model: the camera matrix of
    the last intrinsics and the coplanarity of each subset of object points used (an SVD per
    call otherwise). Keyed by the objects' identities and the subset's mask."""

    def __init__(self):
        self._K_of = None
        self._K = None
        self._P_of = None
        self._planar: dict[bytes, bool] = {}

    def K(self, intrinsics: Intrinsics) -> np.ndarray:
        if intrinsics is not self._K_of:
            self._K, self._K_of = intrinsics.K, intrinsics
        return self._K

    def coplanar(self, P: np.ndarray, use: np.ndarray, obj: np.ndarray) -> bool:
        if P is not self._P_of:
            self._planar, self._P_of = {}, P
        key = use.tobytes()
        planar = self._planar.get(key)
        if planar is None:
            planar = self._planar[key] = _is_coplanar(obj)
        return planar


_cache = _PnPCache()

#: Relative tolerance of :func:`square_frame`'s test that four points make a square.
_SQUARE_TOL = 1e-6


def square_frame(object_points: np.ndarray) -> np.ndarray | None:
    """``oMt`` (4, 4): the frame t of a square target in the object frame o, for the corners
    (4, 3) [m] in ``SOLVEPNP_IPPE_SQUARE``'s order, or None if they make no such square.

    OpenCV's IPPE_SQUARE wants the corners at ``(-l/2, l/2, 0)``, ``(l/2, l/2, 0)``,
    ``(l/2, -l/2, 0)``, ``(-l/2, -l/2, 0)`` of a frame t centred on the square: t's x axis runs
    from corner 0 to corner 1, its y axis from corner 3 to corner 0, z = x cross y.
    """
    P = np.asarray(object_points, dtype=float)
    if P.shape != (4, 3):
        return None
    x, y = P[1] - P[0], P[0] - P[3]
    side = float(np.linalg.norm(x))
    if not side > 0:
        return None
    tol = _SQUARE_TOL * side
    if (abs(np.linalg.norm(y) - side) > tol or abs(x @ y) > tol * side
            or np.linalg.norm(P[2] - (P[1] - y)) > tol):
        return None
    R = np.column_stack([x / side, y / side, np.cross(x, y) / side ** 2])
    oMt = np.eye(4)
    oMt[:3, :3], oMt[:3, 3] = R, P.mean(axis=0)
    return oMt


def _pose_of_square(img: np.ndarray, P: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """cMo (4, 4) from the 4 corners' pixels (4, 2) by IPPE_SQUARE + LM, or None."""
    oMt = square_frame(P)
    if oMt is None:
        return None
    R, c = oMt[:3, :3], oMt[:3, 3]
    obj = (P - c) @ R  # the corners in t: (+-l/2, +-l/2, 0)
    obj[:, 2] = 0.0
    try:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
    except cv2.error:
        return None
    cMt = np.eye(4)
    cMt[:3, :3] = cv2.Rodrigues(rvec)[0]
    cMt[:3, 3] = tvec.ravel()
    tMo = np.eye(4)
    tMo[:3, :3], tMo[:3, 3] = R.T, -R.T @ c
    return cMt @ tMo


def pose_from_points(
    uv: np.ndarray,
    visible: np.ndarray,
    intrinsics: Intrinsics,
    object_points: np.ndarray,
    method: int | None = None,
) -> np.ndarray | None:
    """Camera pose ``cMo`` (4x4, pose of the target frame o in the optical frame c).

    Args:
        uv: shape (N, 2) measured pixels (NaN allowed where not visible).
        visible: shape (N,) bool, which rows of ``uv`` to use.
        intrinsics: the controller's camera model (its calibration error propagates).
        object_points: shape (N, 3), the points in the target frame [m].
        method: an OpenCV ``SOLVEPNP_*`` flag instead of the choice below.
            ``SOLVEPNP_IPPE_SQUARE`` (a square tag, ``vsrl.vision.tag``) needs the 4 corners
            of a square in its order (:func:`square_frame`), all visible.
    Returns:
        4x4 ``cMo``, or None with fewer than 4 usable points or when the solver fails.

    Coplanar points use ``SOLVEPNP_IPPE`` (exact for a plane, returns the better of the
    two plane solutions), others ``SOLVEPNP_SQPNP``; both are then refined by
    Levenberg-Marquardt on the reprojection error (``solvePnPRefineLM``).
    """
    uv = np.asarray(uv, dtype=float)
    P = np.asarray(object_points, dtype=float)
    vis = np.asarray(visible, dtype=bool)
    n = len(P)
    if P.shape != (n, 3) or uv.shape != (n, 2) or vis.shape != (n,):
        raise ValueError(f"bad shapes: expected uv (N, 2), visible (N,), object_points (N, 3); got "
                         f"{uv.shape}, {vis.shape}, {P.shape}")
    use = vis & np.isfinite(uv).all(axis=1)
    if np.count_nonzero(use) < 4:
        return None
    obj, img = P[use], uv[use]
    K = _cache.K(intrinsics)
    if method == cv2.SOLVEPNP_IPPE_SQUARE:
        cMo = _pose_of_square(img, obj, K) if n == 4 and use.all() else None
        return cMo if cMo is not None and np.all(np.isfinite(cMo)) else None
    if method is not None:
        flag = method
    else:
        # The same object points recur every call (a caller's model array): their
        # coplanarity is remembered per subset instead of an SVD each time.
        planar = _cache.coplanar(object_points, use, obj) if P is object_points else _is_coplanar(obj)
        flag = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_SQPNP
    try:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=flag)
        if not ok:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
    except cv2.error:
        return None
    cMo = np.eye(4)
    cMo[:3, :3] = cv2.Rodrigues(rvec)[0]
    cMo[:3, 3] = tvec.ravel()
    return cMo if np.all(np.isfinite(cMo)) else None


@dataclass(frozen=True)
class DepthSettings:
    """The depth estimate's settings (a task's ``[depth]`` table).

    Attributes:
        mode: ``"true"``, ``"pnp"`` or ``"constant"`` (see the module docstring).
        constant_m: the depth [m] of every point in mode ``"constant"``, > 0. 0.5 m is the
            depth of the target at the paper's initial poses (camera at Z = -0.5 m in o,
            target plane at Z = 0); set it to the desired depth for the classic ``Z = Z*``.
        factor: modelling error, ``Z_hat = factor * Z`` (paper: 3 and 0.3), > 0.
    """

    mode: Literal["true", "pnp", "constant"] = "true"
    constant_m: float = 0.5
    factor: float = 1.0

    def __post_init__(self) -> None:
        _checks.choice("mode", self.mode, MODES)
        _checks.positive("factor", self.factor)
        _checks.positive("constant_m", self.constant_m)


class DepthEstimator:
    """Estimated depths ``Z_hat`` of the model points in the optical frame.

    Args:
        mode: ``"true"``, ``"pnp"`` or ``"constant"``.
        factor: modelling error, ``Z_hat = factor * Z``, > 0 (DepthSettings.factor).
        constant: the depth [m] of every point in ``"constant"`` mode, > 0
            (DepthSettings.constant_m).
    """

    def __init__(self, mode: str, factor: float = DepthSettings.factor,
                 constant: float = DepthSettings.constant_m) -> None:
        DepthSettings(mode=mode, constant_m=constant, factor=factor)  # the range checks
        self.mode = mode
        #: The ``SOLVEPNP_*`` flag of mode "pnp" (:func:`pose_from_points`), None for its own
        #: choice; a tag target sets ``SOLVEPNP_IPPE_SQUARE``.
        self.pnp_method: int | None = None
        self.factor = float(factor)
        self.constant = float(constant)
        self._last: np.ndarray | None = None  # last PnP depths, before the factor
        self.last_pose: np.ndarray | None = None  # last PnP cMo

    @classmethod
    def from_settings(cls, settings: DepthSettings) -> DepthEstimator:
        return cls(settings.mode, factor=settings.factor, constant=settings.constant_m)

    def reset(self) -> None:
        """Forget the last PnP estimate (start of an episode)."""
        self._last = None
        self.last_pose = None

    def estimate(
        self,
        uv: np.ndarray,
        visible: np.ndarray,
        intrinsics: Intrinsics,
        object_points: np.ndarray,
        true_depth: np.ndarray | None = None,
    ) -> np.ndarray:
        """Depths ``Z_hat`` (N,) [m] of all N model points, NaN where unknown.

        ``"pnp"`` gives the depth of every model point (the invisible ones too) from the
        pose of the visible ones; with fewer than 4 visible points it repeats the last
        estimate, or NaN before any. ``true_depth`` (N,) [m] is required in ``"true"``.
        """
        n = len(np.asarray(object_points))
        if self.mode == "true":
            if true_depth is None:
                raise ValueError("depth mode 'true' needs true_depth")
            Z = np.asarray(true_depth, dtype=float)
            if Z.shape != (n,):
                raise ValueError(f"true_depth must have shape ({n},), got {Z.shape}")
        elif self.mode == "constant":
            Z = np.full(n, self.constant)
        else:
            cMo = pose_from_points(uv, visible, intrinsics, object_points, method=self.pnp_method)
            if cMo is not None:
                P = np.asarray(object_points, dtype=float)
                self._last = P @ cMo[2, :3] + cMo[2, 3]
                self.last_pose = cMo
            Z = self._last if self._last is not None else np.full(n, np.nan)
        return self.factor * Z
