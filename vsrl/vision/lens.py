"""Lens distortion (Brown-Conrady, OpenCV's 5-coefficient model); calibration files are read
by :mod:`vsrl.vision.calibration_files`.

A real camera's image of a point at normalised pinhole coordinates ``(x, y)`` (Eq 6) lands at

    r^2 = x^2 + y^2
    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

and then ``u = u0 + fu x_d``, ``v = v0 + fv y_d``: the convention of ``cv2.projectPoints``
with ``dist = (k1, k2, p1, p2, k3)``. MuJoCo renders the ideal pinhole image; the distorted
image is that render resampled through maps computed once (:class:`DistortionMaps`), and a
controller that knows the lens undistorts its measured pixels with ``cv2.undistortPoints``
(:meth:`Distortion.undistort_pixels`) before the interaction matrix.

Where the distorted view reaches outside the ideal render (barrel distortion at the corners)
the resampled pixels repeat the render's border; a blob there is partly fictitious, so the
feature pipeline's border rejection is what keeps it out of the measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from vsrl.util import checks as _checks
from .camera import Intrinsics

#: Coefficient names in OpenCV's order.
COEFFICIENTS = ("k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class Distortion:
    """Brown-Conrady coefficients (dimensionless, on normalised coordinates)."""

    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self) -> None:
        for name in COEFFICIENTS:
            _checks.real(name, getattr(self, name))
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def coefficients(self) -> np.ndarray:
        """``(k1, k2, p1, p2, k3)``, shape (5,), as OpenCV takes them."""
        return np.array([getattr(self, n) for n in COEFFICIENTS])

    @property
    def is_identity(self) -> bool:
        return not np.any(self.coefficients)

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Ideal normalised coordinates (N, 2) -> distorted normalised coordinates (N, 2)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return np.column_stack((xd, yd))

    def distort_pixels(self, uv: np.ndarray, K: Intrinsics) -> np.ndarray:
        """Ideal pixels (N, 2) of camera ``K`` -> where the distorted camera images them (N, 2)."""
        return K.to_pixels(self.distort_normalized(K.to_normalized(uv)))

    def undistort_pixels(self, uv: np.ndarray, K: Intrinsics) -> np.ndarray:
        """Distorted pixels (N, 2) -> ideal pinhole pixels (N, 2) of ``K`` (``cv2.undistortPoints``
        with P = K, iterated to 1e-10 in normalised units). NaN rows stay NaN."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        out = np.full_like(uv, np.nan)
        ok = np.isfinite(uv).all(axis=1)
        if self.is_identity or not ok.any():
            out[ok] = uv[ok]
            return out
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        und = cv2.undistortPoints(uv[ok].reshape(-1, 1, 2), K.K, self.coefficients, R=None, P=K.K,
                                  criteria=criteria)
        out[ok] = und.reshape(-1, 2)
        return out

    def check_folds(self, K: Intrinsics, samples: int = 64) -> None:
        """Raise ``SettingError`` when the distortion folds the image: the ideal -> distorted map
        must keep a positive Jacobian determinant over the ideal view that the distorted image
        covers (normalised radii up to 1.5x the image's corner radius, sampled on a grid)."""
        corners = K.to_normalized(np.array([[-0.5, -0.5], [K.width - 0.5, K.height - 0.5],
                                            [-0.5, K.height - 0.5], [K.width - 0.5, -0.5]]))
        r_max = 1.5 * float(np.max(np.hypot(corners[:, 0], corners[:, 1])))
        g = np.linspace(-r_max, r_max, samples)
        x, y = np.meshgrid(g, g)
        pts = np.column_stack((x.ravel(), y.ravel()))
        pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= r_max]
        h = 1e-6 * r_max
        dx = (self.distort_normalized(pts + [h, 0]) - self.distort_normalized(pts - [h, 0])) / (2 * h)
        dy = (self.distort_normalized(pts + [0, h]) - self.distort_normalized(pts - [0, h])) / (2 * h)
        det = dx[:, 0] * dy[:, 1] - dx[:, 1] * dy[:, 0]
        if not np.all(det > 0):
            bad = pts[np.argmin(det)]
            raise _checks.SettingError(
                "distortion", tuple(self.coefficients.tolist()),
                f"must not fold the image (it maps two view directions to one pixel near normalised "
                f"({bad[0]:.2f}, {bad[1]:.2f}), radius {math.hypot(*bad):.2f}; the image corner is at "
                f"radius {r_max / 1.5:.2f})")


class DistortionMaps:
    """Resamples an ideal pinhole render into the distorted camera's image.

    For every pixel of the distorted image the map holds the ideal-image pixel it sees
    (``Distortion.undistort_pixels`` of the pixel grid), computed once and converted to
    OpenCV's fixed-point layout, so each frame costs one ``cv2.remap`` (bilinear).

    Args:
        K: intrinsics of the ideal render and of the distorted camera (same fu, fv, u0, v0).
        distortion: the lens.
    """

    def __init__(self, K: Intrinsics, distortion: Distortion):
        self.K, self.distortion = K, distortion
        u, v = np.meshgrid(np.arange(K.width, dtype=float), np.arange(K.height, dtype=float))
        ideal = distortion.undistort_pixels(np.column_stack((u.ravel(), v.ravel())), K)
        map_x = ideal[:, 0].reshape(K.height, K.width).astype(np.float32)
        map_y = ideal[:, 1].reshape(K.height, K.width).astype(np.float32)
        self._map1, self._map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)

    def apply(self, image: np.ndarray) -> np.ndarray:
        """Ideal render (H, W[, C]) uint8 -> distorted image of the same shape."""
        return cv2.remap(image, self._map1, self._map2, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)


def load_calibration(path: str | Path) -> tuple[Intrinsics, Distortion]:
    """Intrinsics and distortion from a calibration file: ROS camera_info YAML, OpenCV
    FileStorage YAML/XML/JSON or ViSP XML, told apart by content
    (:func:`vsrl.vision.calibration_files.read_calibration`). Raises ValueError
    (``CalibrationFileError``) naming the file and what is wrong."""
    from .calibration_files import read_calibration

    cal = read_calibration(path)
    return cal.intrinsics, cal.distortion


@dataclass(frozen=True)
class CameraSettings:
    """The true camera: its image size, its intrinsics (explicit, or from the vertical field of
    view with square pixels and the optical axis through the image centre) and its lens.

    Attributes:
        width, height: image size [px].
        fovy_deg: vertical field of view [deg], used when fx, fy, cx, cy are not given.
        fx, fy, cx, cy: focal lengths and principal point [px], pixel-centre convention
            (camera.py); all four or none.
        distortion: (k1, k2, p1, p2, k3).
    """

    width: int
    height: int
    fovy_deg: float
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        given = [n for n in ("fx", "fy", "cx", "cy") if getattr(self, n) is not None]
        if given and len(given) != 4:
            missing = [n for n in ("fx", "fy", "cx", "cy") if n not in given]
            raise _checks.SettingError(missing[0], None, f"must be given with {', '.join(given)} "
                                       "(all four intrinsics or none)")
        if given:
            for name in ("fx", "fy"):
                _checks.positive(name, getattr(self, name))
            for name, size in (("cx", self.width), ("cy", self.height)):
                _checks.in_range(name, getattr(self, name), -0.5, size - 0.5, low_open=False,
                                 high_open=False)
        if len(self.distortion) != 5:
            raise _checks.SettingError("distortion", self.distortion, "must be 5 numbers (k1 k2 p1 p2 k3)")
        self.lens.check_folds(self.intrinsics)

    @property
    def explicit(self) -> bool:
        """Whether fx, fy, cx, cy are given (else the field of view sets the intrinsics)."""
        return self.fx is not None

    @property
    def intrinsics(self) -> Intrinsics:
        if self.explicit:
            return Intrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)
        return Intrinsics.from_fovy(self.fovy_deg, self.width, self.height)

    @property
    def lens(self) -> Distortion:
        return Distortion(*self.distortion)


@dataclass(frozen=True)
class CameraFileSettings:
    """The true camera as a task file gives it (a task's ``[camera]`` table), beside the scene's
    image size and field of view.

    Attributes:
        fx, fy, cx, cy: intrinsics [px] that replace the field of view (all four or none; the
            principal point must lie in the image: checked by :class:`CameraSettings`).
        distortion: Brown-Conrady (k1, k2, p1, p2, k3), checked not to fold the image.
        calibration_file: a calibration file (ROS camera_info YAML, OpenCV YAML/XML/JSON or
            ViSP XML: ``vsrl.vision.calibration_files``; relative to the task file) that gives
            all of them instead; its image size must be the scene's (read by the servo
            environment).
        controller_distortion: ``"known"``: the measured pixels are undistorted
            (cv2.undistortPoints) before the controller sees them; ``"ignored"``: they are
            handed over distorted. The calibration error of the disturbances applies to the
            controller's intrinsics either way.
    """

    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    calibration_file: str = ""
    controller_distortion: Literal["known", "ignored"] = "known"

    def __post_init__(self) -> None:
        # Their ranges (fx, fy > 0, the principal point in the image) are CameraSettings', which
        # needs the image size: the task config builds it to check them.
        for name in ("fx", "fy", "cx", "cy"):
            if getattr(self, name) is not None:
                _checks.real(name, getattr(self, name))
        if len(self.distortion) != 5:
            raise _checks.SettingError("distortion", self.distortion, "must be 5 numbers (k1 k2 p1 p2 k3)")
        for k in self.distortion:
            _checks.real("distortion", k)
        _checks.choice("controller_distortion", self.controller_distortion, ("known", "ignored"))

    def build(self, scene) -> CameraSettings:
        """The camera of these keys on ``scene``'s image (anything with width, height and
        fovy_deg); a calibration file is read by the servo environment."""
        return CameraSettings(width=scene.width, height=scene.height, fovy_deg=scene.fovy_deg,
                              fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy,
                              distortion=tuple(self.distortion))
