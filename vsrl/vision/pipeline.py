"""The feature pipeline of one episode: image (or exact projection) -> measured features.

Per observation: blob detection and tracking on the rendered image (or, for the "apriltag"
target, the tag's corners found by ``vsrl.vision.tag``; or the exact projection, through the
lens when the camera has one), the pixel noise of the disturbances,
an optional moving average, the undistortion of the pixels when the controller knows the lens,
and the depth estimate the controller uses (Section 6.2.2's modelling error included).
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from vsrl.util import checks as _checks

from .blobs import detect_blobs
from .camera import Intrinsics
from .depth import DepthEstimator
from .disturbances import PixelNoise
from .exact import ExactFeatures, points_in_camera
from .lens import Distortion
from .tracker import PointTracker


def _default(fn, name: str):
    """The default of a function's argument: the detector and the tracker declare theirs."""
    return inspect.signature(fn).parameters[name].default


@dataclass(frozen=True)
class FeatureSettings:
    """The feature pipeline's settings and the measurement's timing (a task's ``[features]``).

    Attributes:
        source: ``"pixels"`` (blobs in the rendered image) or ``"exact"`` (the projection).
        threshold: grey level in (0, 255) between blob and background, or ``"otsu"``: Otsu's
            threshold of each image (for changing light); the paper's tasks keep the fixed 60
            of their committed runs.
        min_area_px, max_area_px: accepted blob area [px], 0 < min < max (detect_blobs'
            min_area by default).
        gate_px: the tracker's gating distance [px] (PointTracker's default).
        filter_iterations: moving average of the measured pixels over this many iterations
            (1 = raw measurements), before every controller alike: a noise filter.
        latency_iterations: the controller sees the measurement taken this many iterations
            ago (camera, transport and processing delay), >= 0 (and below
            controller.lost_target_iterations, checked by the task config). Before the start
            the camera rests at the start pose, so the first iterations see the start
            measurement.
        drop_probability: probability in [0, 1) that a frame is lost: no new measurement that
            iteration; the controller gets the last one again, flagged stale.
    """

    source: Literal["pixels", "exact"] = "pixels"
    threshold: float | Literal["otsu"] = 60.0
    min_area_px: float = _default(detect_blobs, "min_area")
    max_area_px: float = 20000.0
    gate_px: float = _default(PointTracker, "gate_px")
    filter_iterations: int = 1
    latency_iterations: int = 0
    drop_probability: float = 0.0

    def __post_init__(self) -> None:
        _checks.choice("source", self.source, ("pixels", "exact"))
        if self.threshold != "otsu":
            _checks.in_range("threshold", self.threshold, 0.0, 255.0, high_open=True)
        _checks.positive("min_area_px", self.min_area_px)
        _checks.positive("max_area_px", self.max_area_px)
        _checks.positive("gate_px", self.gate_px)
        _checks.integer("filter_iterations", self.filter_iterations, 1)
        _checks.integer("latency_iterations", self.latency_iterations, 0)
        _checks.in_range("drop_probability", self.drop_probability, 0.0, 1.0, low_open=False,
                         high_open=True)
        if self.min_area_px >= self.max_area_px:
            raise _checks.SettingError("min_area_px", self.min_area_px,
                                       f"must be below max_area_px ({self.max_area_px:g})")

    @property
    def threshold_level(self) -> float | None:
        """The fixed grey level, or None for Otsu's threshold of each image."""
        return None if self.threshold == "otsu" else self.threshold


@dataclass
class FeaturePipeline:
    """Turns an observation into measured features (pixels, visibility, estimated depths)."""

    source: str  # "pixels" or "exact"
    intrinsics: Intrinsics  # true camera
    intrinsics_ctrl: Intrinsics  # what the controller believes
    points_o: np.ndarray  # (N, 3) target points in the paper frame o [m]
    tracker: PointTracker
    exact: ExactFeatures
    noise: PixelNoise
    depth: DepthEstimator
    threshold: float | None
    min_area: float
    max_area: float
    filter_iterations: int = 1
    #: The blob detector (image -> centroids, areas); an attribute so a benchmark can time it.
    detect: Callable = detect_blobs
    #: The true camera's lens (None: ideal pinhole): the exact projection goes through it.
    lens: Distortion | None = None
    #: The lens the controller knows (None: it takes the pixels as they are): measured pixels
    #: are undistorted with it and its intrinsics before the controller sees them.
    lens_ctrl: Distortion | None = None
    #: oMc -> (N,) bool of the points something in the scene hides (for the exact projection,
    #: which sees through geometry; the render needs none), or None.
    occluded: Callable | None = None
    #: The tag detector of the "apriltag" target (``vsrl.vision.tag.TagDetector``), or None:
    #: with it the rendered features are the tag's corners, identified by the tag's own corner
    #: order, instead of tracked blobs.
    tag: object | None = None
    _history: list = dataclasses.field(default_factory=list)

    def seed(self, oMc: np.ndarray) -> None:
        """Seed identities from the raw projection at a known pose (points may be off-image)."""
        P_c = points_in_camera(oMc, self.points_o)
        in_front = P_c[:, 2] > 1e-6
        pred = np.full((len(P_c), 2), np.nan)
        pred[in_front] = self.intrinsics.project(P_c[in_front])
        if self.lens is not None:
            pred = self.lens.distort_pixels(pred, self.intrinsics)
        self.tracker.reset(pred)
        self.depth.reset()
        self._history.clear()

    def _smooth(self, uv: np.ndarray, visible: np.ndarray) -> np.ndarray:
        """Moving average over the last `filter_iterations` measurements of each visible
        point (a point's history restarts when it leaves the view)."""
        self._history.append(uv)
        del self._history[:-self.filter_iterations]
        stack = np.array(self._history)
        out = np.full_like(uv, np.nan)
        for i in np.flatnonzero(visible):
            col = stack[:, i, :]
            seen = np.all(np.isfinite(col), axis=1)
            # Only the trailing run of frames in which the point was seen.
            start = len(seen) - int(np.argmin(seen[::-1])) if not seen.all() else 0
            out[i] = col[start:].mean(axis=0)
        return out

    def true_depth(self, oMc: np.ndarray) -> np.ndarray:
        return points_in_camera(oMc, self.points_o)[:, 2]

    def measure(self, image: np.ndarray, oMc: np.ndarray, noisy: bool = True):
        """(uv (N,2) as the controller gets them: measured with noise, undistorted if it knows
        the lens; visible (N,); Z_hat (N,); uv_clean (N,2): the noise-free measurement in the
        camera's own (distorted) image)."""
        Z_true = None
        if self.source == "pixels" and self.tag is not None:
            # A cut tag's corners from Otsu's level of each image, whatever features.threshold
            # (the blobs' level) says: a fixed level loses them in dim light (docs/tag.md).
            uv, visible = self.tag.measure(image, self.tracker, None, len(self.points_o))
        elif self.source == "pixels":
            centroids, areas = self.detect(image, threshold=self.threshold, min_area=self.min_area,
                                           max_area=self.max_area)
            uv, visible = self.tracker.update(centroids, areas)
        else:
            # The exact projection's depths are the true ones (the same transform).
            uv, visible, Z_true = self.exact.measure(oMc)
            if self.occluded is not None:
                hidden = self.occluded(oMc)
                if hidden.any():
                    visible = visible & ~hidden
                    uv[hidden] = np.nan
            if self.lens is not None:
                uv = self.lens.distort_pixels(uv, self.intrinsics)
                visible = visible & self.intrinsics.inside(uv, self.exact.margin_px)
                uv[~visible] = np.nan
        uv_meas = self.noise.apply(uv) if noisy else uv.copy()
        if self.filter_iterations > 1:
            uv_meas = self._smooth(uv_meas, visible)
        if self.lens_ctrl is not None:
            uv_meas = self.lens_ctrl.undistort_pixels(uv_meas, self.intrinsics_ctrl)
        if self.depth.mode == "true":  # only mode "true" reads them: no transform otherwise
            if Z_true is None:
                Z_true = self.true_depth(oMc)
        else:
            Z_true = None
        Z_hat = self.depth.estimate(uv_meas, visible, self.intrinsics_ctrl, self.points_o,
                                    true_depth=Z_true)
        return uv_meas, visible, Z_hat, uv
