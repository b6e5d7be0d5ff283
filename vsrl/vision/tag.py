"""A printed fiducial tag as the target: its texture, its detection, and its corners as the
four feature points (the "apriltag" target, docs/tag.md).

The tag is an AprilTag (``tag36h11`` by default) or ArUco marker of OpenCV's ``aruco`` module.
Its outer black square is the paper's 0.2 m square: the square's four corners are the four
target points, at the positions of the "points" target (sites ``point_0..point_3``), so the
geometry of Tables 1-2 and the desired features are the paper's. The printed sheet is 0.25 m
wide: the black square and a white quiet zone of 2.5 cm around it (one cell of tag36h11).

Correspondence comes from the tag itself: OpenCV returns a marker's corners in the marker's
own order (top-left, top-right, bottom-right, bottom-left of the printed marker, clockwise
in the image of an upright marker); the texture is laid on the plate so that corner k is the
point ``point_k`` (``CORNER_TO_POINT``, the identity), whatever the camera's roll.

A tag only partly in view cannot be decoded (the detector needs the whole black border and
the code inside). Its corners in view are then found as the vertices of the dark square cut by
the image border (:func:`partial_corners`) and identified by the pipeline's tracker, as blobs
are; without a tracker none is reported. docs/tag.md measures what the servo does with that at
the Table 2 start.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vsrl.util import checks as _checks

from .blobs import to_grey

#: Tag families (``scene.tag_family``) and their OpenCV dictionaries: the AprilTag families and
#: a few ArUco dictionaries.
FAMILIES = {
    "tag36h11": cv2.aruco.DICT_APRILTAG_36h11,
    "tag36h10": cv2.aruco.DICT_APRILTAG_36h10,
    "tag25h9": cv2.aruco.DICT_APRILTAG_25h9,
    "tag16h5": cv2.aruco.DICT_APRILTAG_16h5,
    "aruco_4x4_50": cv2.aruco.DICT_4X4_50,
    "aruco_5x5_100": cv2.aruco.DICT_5X5_100,
    "aruco_6x6_250": cv2.aruco.DICT_6X6_250,
    "aruco_original": cv2.aruco.DICT_ARUCO_ORIGINAL,
}
DEFAULT_FAMILY = "tag36h11"

#: Side of the tag's outer black square [m] (the paper's square, between the target points).
TAG_SIZE_M = 0.2
#: Side of the printed sheet [m]: the black square and a white quiet zone around it.
SHEET_SIZE_M = 0.25
#: Point index of each detected corner (OpenCV's corner order -> point_0..point_3): the
#: texture is laid so that the marker's top-left corner is point_0, and so on clockwise.
CORNER_TO_POINT = (0, 1, 2, 3)
#: The PnP of a tag's corners (PBVS, depth mode "pnp"): OpenCV's IPPE for a square, with the
#: corners in its order, which is the tag's (``vsrl.vision.depth.square_frame``).
PNP_METHOD = cv2.SOLVEPNP_IPPE_SQUARE
#: Name of the texture in the scene file that the tag is printed into at compile time.
TEXTURE_NAME = "tag_print"
#: Texels across the black square: at least ~29 px per cell of the render at the desired
#: pose (232 px across the square at 0.5 m), so the texture is never magnified much.
_TARGET_TEXELS = 256
#: Grey levels of the print [0-255]: the plate's white (0.96) and the discs' black (0.02).
_WHITE, _BLACK = 245, 5


def dictionary(family: str) -> cv2.aruco.Dictionary:
    """The OpenCV dictionary of a tag family of ``FAMILIES``."""
    _checks.choice("tag_family", family, tuple(FAMILIES))
    return cv2.aruco.getPredefinedDictionary(FAMILIES[family])


def family_size(family: str) -> int:
    """How many tags (ids 0 .. n - 1) a family holds."""
    return int(dictionary(family).bytesList.shape[0])


def check_tag(family: str, tag_id: int) -> None:
    """SettingError (naming ``tag_family`` or ``tag_id``) unless the family exists and holds
    the id."""
    _checks.choice("tag_family", family, tuple(FAMILIES))
    _checks.integer("tag_id", tag_id, 0)
    n = family_size(family)
    if tag_id >= n:
        raise _checks.SettingError("tag_id", tag_id, f"must be below {n}, the size of {family}")


def sheet_image(family: str = DEFAULT_FAMILY, tag_id: int = 0) -> np.ndarray:
    """The printed sheet as a square greyscale image (S, S) uint8, row 0 at the top of the
    printed marker: the marker (its one-cell black border included) over the middle
    ``TAG_SIZE_M / SHEET_SIZE_M`` of the sheet, white around it.

    Every cell is a whole number of texels (about 32 for tag36h11, 256 texels across the
    black square and 320 across the sheet), so the texture's cell edges are exact.
    """
    check_tag(family, tag_id)
    d = dictionary(family)
    cells = d.markerSize + 2  # the code and its one-cell black border
    per_cell = -(-_TARGET_TEXELS // cells)
    # The quiet zone, (sheet - tag) / 2 = tag / 8 on each side, must be whole texels too.
    while (cells * per_cell) % 8:
        per_cell += 1
    side = cells * per_cell
    margin = side // 8
    marker = cv2.aruco.generateImageMarker(d, int(tag_id), side, borderBits=1)
    sheet = np.full((side + 2 * margin,) * 2, _WHITE, np.uint8)
    sheet[margin:margin + side, margin:margin + side] = np.where(marker > 127, _WHITE, _BLACK)
    return sheet


def print_into(spec, family: str = DEFAULT_FAMILY, tag_id: int = 0) -> bool:
    """Print the tag into the texture ``TEXTURE_NAME`` of a MuJoCo ``MjSpec`` (its data replaced
    by :func:`sheet_image`, RGB); False if the spec has no such texture.

    A box's top face carries the texture with its first row along the face's +y edge and its
    first column along -x, so the sheet goes in as it is: the marker's top-left corner lands
    on point_0 (-x, +y of the target body), and so on (``CORNER_TO_POINT``; checked by
    tests/test_tag.py on the render).
    """
    import mujoco

    tex = spec.texture(TEXTURE_NAME)
    if tex is None:
        return False
    sheet = sheet_image(family, tag_id)
    rgb = np.ascontiguousarray(np.repeat(sheet[:, :, None], 3, axis=2))
    tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_NONE
    tex.type = mujoco.mjtTexture.mjTEXTURE_2D
    tex.width, tex.height, tex.nchannel = rgb.shape[1], rgb.shape[0], 3
    tex.data = rgb.tobytes()
    return True


def _bilinear(grey: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Grey levels (float) of ``grey`` at sub-pixel points ``pts`` (..., 2) [px, (u, v)]."""
    shape = pts.shape[:-1]
    flat = pts.reshape(-1, 2).astype(np.float32)
    out = cv2.remap(grey, flat[:, 0].reshape(-1, 1), flat[:, 1].reshape(-1, 1), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.astype(float).reshape(shape)


def refine_by_edges(grey: np.ndarray, corners: np.ndarray, cells: int, *,
                    near_fraction: float = 0.6, max_shift_px: float = 1.5,
                    degree: int = 2) -> np.ndarray:
    """Corners (4, 2) [px] of the tag's outer square as the intersections of its sides, each
    side a curve (a parabola by default) fitted to sub-pixel edge points near the corner.

    cornerSubPix (the detector's refinement) weighs the corner's tip, whose blur rounds the
    corner; on the render that leaves the corners 0.1-0.2 px inside the square at the Table 1
    start (docs/tag.md). Here each side is sampled every pixel along its length: the edge is
    where the grey profile across it (bilinear samples every 0.25 px, half a cell wide at
    most) crosses midway between the black border and the white quiet zone. The edge points
    within ``near_fraction`` of the side length of a corner (and more than 2 px from it) fit
    that corner's two sides: the offset across the side as a polynomial of ``degree`` in the
    distance along it (a straight side for a pinhole, and the bow a lens gives it with
    degree 2), intersected by Newton's method on their tangents. A corner keeps its input
    position when a side yields too few points or the intersection moves it by more than
    ``max_shift_px``. Measured (docs/bench/tag_accuracy.md, docs/tag.md): within 0.04 px on
    average and 0.22 px at most without a lens, 0.25 px at most with the strong lens
    (k1 = -0.25), where lines over the nearest quarter of each side left 0.36 px.

    Args:
        grey: (H, W) uint8 image; corners: (4, 2) [px] in a cyclic order (either direction);
        cells: modules across the outer square (the marker's code and its black border).
    """
    c = np.asarray(corners, dtype=float)
    centre = c.mean(axis=0)
    out = c.copy()
    curves: dict[tuple[int, int], tuple | None] = {}  # (corner, side) -> fitted side
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        length = float(np.linalg.norm(b - a))
        if length < 8.0:
            return c
        d = (b - a) / length
        n = np.array([-d[1], d[0]])
        if n @ ((a + b) / 2 - centre) < 0:
            n = -n  # outward, toward the white quiet zone
        half = float(np.clip(0.5 * length / cells, 1.5, 4.0))
        t = np.arange(-half, half + 1e-9, 0.25)
        s = np.arange(2.0, length - 2.0 + 1e-9, 1.0)
        base = a + s[:, None] * d
        prof = _bilinear(grey, base[:, None, :] + t[None, :, None] * n)  # (S, T)
        q = max(1, len(t) // 4)
        lo, hi = prof[:, :q].mean(axis=1), prof[:, -q:].mean(axis=1)
        level = 0.5 * (lo + hi)
        above = prof >= level[:, None]
        ok = (hi - lo) > 20.0
        # The first sample past the level from the inside out, and the crossing before it.
        j = np.argmax(above, axis=1)
        ok &= (j > 0) & above[np.arange(len(s)), j]
        j = np.maximum(j, 1)
        p0, p1 = prof[np.arange(len(s)), j - 1], prof[np.arange(len(s)), j]
        frac = np.where(p1 > p0, (level - p0) / np.where(p1 > p0, p1 - p0, 1.0), 0.5)
        cross = t[j - 1] + 0.25 * np.clip(frac, 0.0, 1.0)
        pts = base + cross[:, None] * n
        pts, s_ok = pts[ok], s[ok]
        for end, dist, sign in ((k, s_ok, 1.0), ((k + 1) % 4, length - s_ok, -1.0)):
            sel = (dist > 2.0) & (dist <= near_fraction * length)
            curves[(end, k)] = _fit_curve(pts[sel], c[end], sign * d, degree)
    for k in range(4):
        x = _intersect(curves[(k, (k - 1) % 4)], curves[(k, k)])
        if x is not None and np.linalg.norm(x - c[k]) <= max_shift_px:
            out[k] = x
    return out


def _fit_curve(points: np.ndarray, origin: np.ndarray, direction: np.ndarray, degree: int):
    """A side near a corner as offset(s) = polynomial of the distance s from ``origin`` along
    ``direction``: (origin, direction, normal, coefficients), or None with too few points."""
    if len(points) < degree + 4:
        return None
    normal = np.array([-direction[1], direction[0]])
    rel = points - origin
    s_, o = rel @ direction, rel @ normal
    deg = degree if np.ptp(s_) > 10.0 else 1
    return origin, direction, normal, np.polyfit(s_, o, deg)


def _intersect(c1, c2, iterations: int = 6) -> np.ndarray | None:
    """Where two fitted sides (``_fit_curve``) meet near both origins: Newton on their
    tangents, starting at the origins."""
    if c1 is None or c2 is None:
        return None
    s = [0.0, 0.0]
    x = None
    for _ in range(iterations):
        P, T = [], []
        for (o, d, n, coef), si in zip((c1, c2), s):
            P.append(o + si * d + np.polyval(coef, si) * n)
            T.append(d + np.polyval(np.polyder(coef), si) * n)
        A = np.column_stack([T[0], -T[1]])
        if abs(np.linalg.det(A)) < 1e-6:
            return None
        alpha, _ = np.linalg.solve(A, P[1] - P[0])
        x = P[0] + alpha * T[0]
        s = [float((x - c1[0]) @ c1[1]), float((x - c2[0]) @ c2[1])]
    return x


def partial_corners(grey: np.ndarray, threshold: float | None = None, *,
                    min_area_px: float = 200.0, border_px: float = 4.0) -> np.ndarray:
    """Candidate corners (M, 2) [px] of a tag cut by the image border: the vertices of each
    large dark region's convex hull that lie inside the image (a region's hull runs along the
    tag's outer edges and the image border, never into its code), refined by cornerSubPix.

    Args:
        grey: (H, W) uint8; threshold: grey level between the black print and the white
            sheet (None: Otsu's, what the pipeline uses: a fixed level
            loses the cut tag in the dim end of the [lighting] range); min_area_px: smallest dark region considered [px];
            border_px: vertices this close to the image border are where the square leaves
            the image, not its corners.
    """
    h, w = grey.shape
    if threshold is None:
        threshold, _ = cv2.threshold(grey, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    dark = (grey < threshold).astype(np.uint8)
    contours, _ = cv2.findContours(dark, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    found = []
    for contour in contours:
        if cv2.contourArea(contour) < min_area_px:
            continue
        hull = cv2.convexHull(contour)
        poly = cv2.approxPolyDP(hull, max(2.0, 0.02 * cv2.arcLength(hull, True)), True).reshape(-1, 2)
        for u, v in poly.astype(float):
            if border_px <= u <= w - 1 - border_px and border_px <= v <= h - 1 - border_px:
                found.append((u, v))
    if not found:
        return np.zeros((0, 2))
    pts = np.array(found, np.float32).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.01)
    cv2.cornerSubPix(grey, pts, (5, 5), (-1, -1), criteria)
    return pts.reshape(-1, 2).astype(float)


@dataclass(frozen=True)
class TagDetection:
    """One detected tag: corners (4, 2) [px] in point order (``point_0..point_3``), and its id."""

    corners: np.ndarray
    tag_id: int


class TagDetector:
    """Finds one tag of a family and id in an image, corners refined to sub-pixel accuracy.

    OpenCV's ``ArucoDetector`` (adaptive thresholds, quadrilateral contours, the code decoded
    with the family's error correction) with ``CORNER_REFINE_SUBPIX`` (``cornerSubPix`` on
    each corner, window ``refine_window_px``, until it moves less than
    ``refine_accuracy_px``). Other markers in view are ignored.

    Args:
        family: a key of ``FAMILIES``.
        tag_id: the id of the target's tag.
        refine_window_px: half-size [px] of cornerSubPix's window (OpenCV's default 5).
        refine_accuracy_px: stop refining when a corner moves less than this [px].
        refine_iterations: at most this many cornerSubPix iterations.
    """

    def __init__(self, family: str = DEFAULT_FAMILY, tag_id: int = 0, *,
                 refine_window_px: int = 5, refine_accuracy_px: float = 0.01,
                 refine_iterations: int = 50, edge_refine: bool = True) -> None:
        check_tag(family, tag_id)
        self.family, self.tag_id = family, int(tag_id)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = int(refine_window_px)
        params.cornerRefinementMinAccuracy = float(refine_accuracy_px)
        params.cornerRefinementMaxIterations = int(refine_iterations)
        self.parameters = params
        self._detector = cv2.aruco.ArucoDetector(dictionary(family), params)
        self._order = np.argsort(CORNER_TO_POINT)
        self._cells = dictionary(family).markerSize + 2
        #: Refine the corners further by intersecting the sides (:func:`refine_by_edges`).
        self.edge_refine = edge_refine

    def detect(self, image: np.ndarray) -> TagDetection | None:
        """The tag in ``image`` (H, W[, 3]) uint8, or None if it is not found whole."""
        grey = to_grey(image)
        corners, ids, _ = self._detector.detectMarkers(grey)
        if ids is None:
            return None
        for c, i in zip(corners, np.asarray(ids).ravel()):
            if int(i) == self.tag_id:
                uv = np.asarray(c, dtype=float).reshape(4, 2)
                if self.edge_refine:
                    uv = refine_by_edges(grey, uv, self._cells)
                return TagDetection(uv[self._order], int(i))
        return None

    def measure(self, image: np.ndarray, tracker=None, threshold: float | None = None,
                n_points: int = 4) -> tuple[np.ndarray, np.ndarray]:
        """(uv (4, 2) [px], NaN rows where not visible; visible (4,) bool).

        The tag found whole: its four corners, identified by the tag's corner order (and the
        ``tracker``, a ``PointTracker``, told where they are). Not found: with a tracker, the
        corners of the partly visible square (:func:`partial_corners`), identified by the
        tracker as blobs are (nearest to where each point was or is predicted, within its
        gate); without one, nothing (module docstring, docs/tag.md).
        """
        if n_points != 4:
            raise ValueError(f"a tag target has 4 points, the scene has {n_points}")
        grey = to_grey(image)
        found = self.detect(grey)
        if found is not None:
            if tracker is not None:
                tracker.update(found.corners)
            return found.corners.copy(), np.ones(4, bool)
        if tracker is None:
            return np.full((4, 2), np.nan), np.zeros(4, bool)
        return tracker.update(partial_corners(grey, threshold))
