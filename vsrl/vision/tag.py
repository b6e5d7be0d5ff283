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
the code inside), so :class:`TagDetector` reports no corner at all then (visibility 0 for
every point); docs/tag.md measures what the servo does with that at the Table 2 start.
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
                 refine_iterations: int = 50) -> None:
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

    def detect(self, image: np.ndarray) -> TagDetection | None:
        """The tag in ``image`` (H, W[, 3]) uint8, or None if it is not found whole."""
        corners, ids, _ = self._detector.detectMarkers(to_grey(image))
        if ids is None:
            return None
        for c, i in zip(corners, np.asarray(ids).ravel()):
            if int(i) == self.tag_id:
                uv = np.asarray(c, dtype=float).reshape(4, 2)
                return TagDetection(uv[self._order], int(i))
        return None

    def measure(self, image: np.ndarray, n_points: int = 4) -> tuple[np.ndarray, np.ndarray]:
        """(uv (4, 2) [px], NaN rows where not visible; visible (4,) bool): every corner when
        the tag is found, none otherwise (module docstring)."""
        if n_points != 4:
            raise ValueError(f"a tag target has 4 points, the scene has {n_points}")
        found = self.detect(image)
        if found is None:
            return np.full((4, 2), np.nan), np.zeros(4, bool)
        return found.corners.copy(), np.ones(4, bool)
