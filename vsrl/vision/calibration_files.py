"""Camera calibration files as people have them, read into intrinsics, lens and image size.

The format is told from the content, not from the file name:

* **ROS camera_info YAML** (what ROS's ``camera_calibration`` and ``camera_info_manager``
  write): ``image_width``, ``image_height``, ``camera_name``, ``camera_matrix``
  ``{rows, cols, data}``, ``distortion_model``, ``distortion_coefficients`` ``{rows, cols,
  data}``, ``rectification_matrix``, ``projection_matrix``. Parsed with PyYAML. The simulated
  camera is the raw one, so K and D are what it uses; R and P describe the rectified image
  (image_proc's) and are only checked for shape and finiteness. ``distortion_model``:
  ``plumb_bob`` (k1 k2 p1 p2 k3), ``rational_polynomial`` only when k4 = k5 = k6 = 0 (then it
  is plumb_bob exactly); anything else (``equidistant``, ...) is refused.
* **OpenCV FileStorage YAML / XML** (``%YAML`` with ``!!opencv-matrix`` tags, or
  ``<opencv_storage>``; OpenCV's calibration sample, ``cv2.FileStorage``): ``image_width``,
  ``image_height``, ``camera_matrix``, ``distortion_coefficients``, read through
  ``cv2.FileStorage`` (its exceptions reported as file errors, not tracebacks).
* **JSON**: OpenCV FileStorage's JSON, or the ROS keys in JSON; matrices as
  ``{"rows", "cols", "data"}`` or nested lists.
* **ViSP XML** (``vpXmlParserCamera``): ``<root><camera>`` with ``<name>``, ``<image_width>``,
  ``<image_height>`` and ``<model>``\\ s of ``<type>`` ``perspectiveProjWithoutDistortion``
  (``px``, ``py``, ``u0``, ``v0``) or ``perspectiveProjWithDistortion`` (also ``kud``,
  ``kdu``); when a camera has both, the one with distortion is read. ViSP's projection is
  ``x' = x (1 + kud r^2)``, ``u = u0 + px x'`` with ``r^2 = x^2 + y^2`` on the undistorted
  normalised point (vpCameraParameters): OpenCV's model with k1 = kud and k2 = p1 = p2 = k3 = 0,
  exactly. ``kdu`` is ViSP's separately fitted first-order *inverse* (pixels -> metres,
  ``r^2`` taken on the distorted point); vsrl inverts the kud model exactly
  (``cv2.undistortPoints``) instead, so ``kdu`` is only checked to be finite.
  ``ProjWithKannalaBrandtDistortion`` (fisheye) is refused. A file with several cameras is
  read only if exactly one has the expected image size.

Every problem raises :class:`CalibrationFileError` (a ValueError) whose message starts with the
file's name and says what is wrong and how the file was read: not found or unreadable, not text
(random bytes), empty, not parseable (with line and column), a missing key (with the keys that
are there), a matrix of the wrong size or with the wrong number of values, a non-finite number,
a camera matrix with skew, a distortion model vsrl does not have, an image size other than the
expected one, a lens that folds the image. This module parses; :func:`read_calibration` is its
one file read.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from vsrl.util import checks as _checks
from .camera import Intrinsics
from .lens import Distortion

#: Format labels of :attr:`Calibration.format`, with the words the error messages use.
FORMATS = {
    "ros": "a ROS camera_info YAML file",
    "opencv-yaml": "an OpenCV FileStorage YAML file",
    "opencv-xml": "an OpenCV FileStorage XML file",
    "json": "a JSON calibration file",
    "visp": "a ViSP camera XML file",
}

#: Coefficient counts OpenCV's calibration produces: k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]].
OPENCV_COUNTS = (4, 5, 8, 12, 14)
#: Names of OpenCV's coefficients past the five vsrl models (all must be 0 to be read).
EXTRA_NAMES = ("k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y")

#: Larger files are refused unread (a ViSP file with its calibration poses is a few kB).
MAX_BYTES = 16 * 2 ** 20

VISP_WITHOUT = "perspectiveProjWithoutDistortion"
VISP_WITH = "perspectiveProjWithDistortion"
VISP_FISHEYE = "ProjWithKannalaBrandtDistortion"


class CalibrationFileError(ValueError):
    """A calibration file that cannot be used; ``str()`` is ``"<file>: <what is wrong>"``."""

    def __init__(self, name: str | Path, problem: str):
        self.name, self.problem = str(name), problem
        super().__init__(f"{name}: {problem}")


@dataclass(frozen=True)
class Calibration:
    """One camera of a calibration file.

    Attributes:
        intrinsics: fx, fy, cx, cy [px] (pixel-centre convention, vision/camera.py) and the
            image size [px] the calibration is for.
        distortion: Brown-Conrady (k1, k2, p1, p2, k3), OpenCV's order.
        format: a key of :data:`FORMATS`.
        camera_name: the file's camera name ("" if it has none).
    """

    intrinsics: Intrinsics
    distortion: Distortion
    format: str
    camera_name: str = ""


def read_calibration(path: str | Path, image_size: tuple[int, int] | None = None) -> Calibration:
    """Read a calibration file (any format of the module docstring).

    Args:
        path: the file.
        image_size: (width, height) [px] the calibration must be for (e.g. the scene's), or None
            to accept any; it also picks the camera of a ViSP file holding several.
    Raises:
        CalibrationFileError: naming the file and what is wrong.
    """
    path = Path(path)
    try:
        if path.is_file() and path.stat().st_size > MAX_BYTES:
            raise CalibrationFileError(path, f"is {path.stat().st_size} bytes, too large for a "
                                       f"calibration file (at most {MAX_BYTES})")
        data = path.read_bytes()
    except FileNotFoundError:
        raise CalibrationFileError(path, "calibration file not found") from None
    except IsADirectoryError:
        raise CalibrationFileError(path, "is a folder, not a calibration file") from None
    except OSError as exc:
        raise CalibrationFileError(path, f"cannot be read ({exc.strerror or exc})") from None
    return parse_calibration(data, str(path), image_size)


def parse_calibration(data: bytes | str, name: str = "<calibration>",
                      image_size: tuple[int, int] | None = None) -> Calibration:
    """:func:`read_calibration` on a file's content (``name`` is used in the messages)."""
    raw = data.encode() if isinstance(data, str) else bytes(data)
    if not raw.strip():
        raise CalibrationFileError(name, "is empty")
    head = raw.lstrip(b"\xef\xbb\xbf \t\r\n")
    if head.startswith(b"<"):
        cal = _xml(raw, name, image_size)
    else:
        text = _text(raw, name)
        if text.lstrip().startswith("{"):
            cal = _mapping(_json(text, name), name, "json")
        elif re.search(r"!!?opencv-(nd-)?matrix", text):
            cal = _opencv(text, name, "opencv-yaml")
        else:
            cal = _mapping(_yaml(text, name), name, "ros")
    if image_size is not None:
        w, h = image_size
        K = cal.intrinsics
        if (K.width, K.height) != (w, h):
            raise _error(name, cal.format, f"the calibration is for {K.width} x {K.height} images, "
                         f"the scene renders {w} x {h} (scene.width, scene.height)")
    return cal


def _error(name: str, fmt: str | None, problem: str) -> CalibrationFileError:
    return CalibrationFileError(name, problem if fmt is None else f"{problem} (read as {FORMATS[fmt]})")


def _text(raw: bytes, name: str) -> str:
    if b"\x00" in raw:
        raise CalibrationFileError(name, f"is not a text file (a NUL byte at offset {raw.index(0)}): "
                                   "random bytes or a binary file, not a calibration")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CalibrationFileError(name, f"is not a text file (byte 0x{raw[exc.start]:02x} at offset "
                                   f"{exc.start} is not UTF-8): random bytes or a binary file, not "
                                   "a calibration") from None


# ---------------------------------------------------------------- YAML and JSON (key mappings)

class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's floats: ``1e-05`` is a number (YAML 1.1 wants a
    dot before the exponent, and the C++ writers of ROS files do not write one)."""


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def _yaml(text: str, name: str) -> Any:
    # OpenCV's "%YAML:1.0" directive is not YAML; any %YAML line gives way (the line stays, so
    # the messages' line numbers are the file's).
    text = re.sub(r"\A(\s*)%YAML[^\n]*", r"\1#", text)
    try:
        return yaml.load(text, Loader=_YamlLoader)  # safe: a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise _error(name, "ros", f"not valid YAML: {what}{where}") from None


def _json(text: str, name: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _error(name, "json", f"not valid JSON: {exc.msg} (line {exc.lineno}, "
                     f"column {exc.colno})") from None


def _mapping(raw: Any, name: str, fmt: str) -> Calibration:
    """The ROS camera_info keys (YAML) or the same keys in JSON (OpenCV's JSON included)."""
    if not isinstance(raw, dict):
        raise _error(name, fmt, f"holds {_kind(raw)}, not a table of calibration keys "
                     "(image_width, image_height, camera_matrix, distortion_coefficients)")
    missing = [k for k in ("image_width", "image_height", "camera_matrix", "distortion_coefficients")
               if k not in raw]
    if missing:
        raise _error(name, fmt, f"missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                     f"(keys found: {_listed(raw)})")
    width, height = (_size(name, fmt, k, raw[k]) for k in ("image_width", "image_height"))
    K = _table_matrix(name, fmt, "camera_matrix", raw["camera_matrix"], (3, 3))
    D = _table_matrix(name, fmt, "distortion_coefficients", raw["distortion_coefficients"], None)
    for key, shape in (("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4))):
        if raw.get(key) is not None:
            _table_matrix(name, fmt, key, raw[key], shape)
    model = raw.get("distortion_model")
    if model is not None and not isinstance(model, str):
        raise _error(name, fmt, f"distortion_model must be a name (plumb_bob), got {model!r}")
    camera_name = raw.get("camera_name", "")
    return _calibration(name, fmt, width, height, K, D.ravel(), model or None,
                        camera_name if isinstance(camera_name, str) else str(camera_name))


def _listed(keys, most: int = 8) -> str:
    """The first ``most`` keys, each cut to 40 characters (a text file's lines can be keys)."""
    keys = [str(k) if len(str(k)) <= 40 else str(k)[:37] + "..." for k in keys]
    shown = ", ".join(keys[:most]) + (f", ... ({len(keys)} in all)" if len(keys) > most else "")
    return shown or "none"


def _kind(value: Any) -> str:
    if value is None:
        return "nothing (an empty document)"
    return {list: "a list", str: "a single string", int: "a single number", float: "a single number",
            bool: "a single boolean"}.get(type(value), f"a {type(value).__name__}")


def _size(name: str, fmt: str, key: str, value: Any) -> int:
    if isinstance(value, str):
        value = _number_text(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not float(value).is_integer() or value <= 0:
        raise _error(name, fmt, f"{key} must be a positive integer, got {value!r}")
    return int(value)


def _number_text(text: str) -> Any:
    try:
        return float(text)
    except ValueError:
        return text


def _numbers(name: str, fmt: str, key: str, values: Any) -> np.ndarray:
    """A list (nested or flat) of numbers -> float array; names the first bad entry."""
    def bad(v):
        return isinstance(v, bool) or not isinstance(v, (int, float))

    def walk(v, at):
        if isinstance(v, list):
            return [walk(x, at + [i]) for i, x in enumerate(v)]
        if isinstance(v, str) and isinstance(_number_text(v), float):
            v = _number_text(v)  # a number the writer quoted
        if bad(v):
            where = "".join(f"[{i}]" for i in at)
            raise _error(name, fmt, f"{key}{where} must be a number, got {v!r}")
        return float(v)

    nested = walk(values, [])
    try:
        arr = np.array(nested, dtype=float)
    except ValueError:
        raise _error(name, fmt, f"{key} has rows of different lengths") from None
    _finite(name, fmt, key, arr)
    return arr


def _finite(name: str, fmt: str | None, key: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        i = int(np.flatnonzero(~np.isfinite(arr.ravel()))[0])
        raise _error(name, fmt, f"{key} holds a non-finite number ({arr.ravel()[i]} at index {i})")


def _table_matrix(name: str, fmt: str, key: str, value: Any, shape: tuple[int, int] | None) -> np.ndarray:
    """``{rows, cols, data}`` or a nested list -> array of ``shape`` (None: any size, as a row)."""
    if isinstance(value, dict):
        absent = [k for k in ("rows", "cols", "data") if k not in value]
        if absent:
            raise _error(name, fmt, f"{key} needs rows, cols and data (missing {', '.join(absent)})")
        rows, cols = (_size(name, fmt, f"{key}.{k}", value[k]) if value[k] != 0 else 0
                      for k in ("rows", "cols"))
        data = value["data"]
        if not isinstance(data, list):
            raise _error(name, fmt, f"{key}.data must be a list of numbers, got {data!r}")
        arr = _numbers(name, fmt, f"{key}.data", data).ravel()
        if arr.size != rows * cols:
            raise _error(name, fmt, f"{key} is {rows} x {cols} but its data holds {arr.size} "
                         f"value{'s' if arr.size != 1 else ''}")
        arr = arr.reshape(rows, cols)
    elif isinstance(value, list):
        arr = _numbers(name, fmt, key, value)
        if arr.ndim == 1:
            arr = arr.reshape(1, -1)
    else:
        raise _error(name, fmt, f"{key} must be a matrix ({{rows, cols, data}} or a list of rows), "
                     f"got {value!r}")
    if shape is not None and arr.shape != shape:
        raise _error(name, fmt, f"{key} must be {shape[0]} x {shape[1]}, got "
                     f"{' x '.join(map(str, arr.shape))}")
    return arr


# ---------------------------------------------------------------- OpenCV FileStorage

def _opencv(text: str, name: str, fmt: str) -> Calibration:
    """OpenCV's YAML or XML, through cv2.FileStorage (in memory)."""
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as exc:
        raise _error(name, fmt, f"OpenCV cannot parse it: {_cv_message(exc)}") from None
    if not fs.isOpened():
        raise _error(name, fmt, "OpenCV cannot parse it")
    try:
        keys = list(fs.root().keys()) if fs.root().isMap() else []
        missing = [k for k in ("image_width", "image_height", "camera_matrix", "distortion_coefficients")
                   if k not in keys]
        if missing:
            raise _error(name, fmt, f"missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                         f"(keys found: {_listed(keys)})")
        width, height = (_cv_size(fs, name, fmt, k) for k in ("image_width", "image_height"))
        K = _cv_matrix(fs, name, fmt, "camera_matrix")
        D = _cv_matrix(fs, name, fmt, "distortion_coefficients")
    except (cv2.error, SystemError) as exc:
        raise _error(name, fmt, f"OpenCV cannot read it: {_cv_message(exc)}") from None
    finally:
        fs.release()
    if K.shape != (3, 3):
        raise _error(name, fmt, f"camera_matrix must be 3 x 3, got {' x '.join(map(str, K.shape))}")
    return _calibration(name, fmt, width, height, K, D.ravel(), None, "")


def _cv_size(fs, name: str, fmt: str, key: str) -> int:
    node = fs.getNode(key)
    if not (node.isInt() or node.isReal()):
        shown = node.string() if node.isString() else f"a {'matrix' if node.isMap() else 'list'}"
        raise _error(name, fmt, f"{key} must be a positive integer, got {shown!r}")
    return _size(name, fmt, key, node.real())


def _cv_matrix(fs, name: str, fmt: str, key: str) -> np.ndarray:
    node = fs.getNode(key)
    if not node.isMap():
        raise _error(name, fmt, f"{key} must be an OpenCV matrix (rows, cols, dt, data)")
    mat = node.mat()
    if mat is None:
        raise _error(name, fmt, f"{key} is not a matrix OpenCV can read")
    arr = np.asarray(mat, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    _finite(name, fmt, key, arr)
    return arr


def _cv_message(exc: BaseException) -> str:
    """cv2.error's text (also behind the SystemError of a failed constructor) without its source
    path and the echoed input: "parsing error: ..." / "assertion failed: !dt.empty()"."""
    cause = exc if isinstance(exc, cv2.error) else (exc.__cause__ or exc.__context__ or exc)
    text = str(cause).strip()
    m = re.search(r"error: \(-?\d+:([^)]*)\)\s*(.*)", text, re.DOTALL)
    if not m:
        return text.splitlines()[0][:200] if text else type(exc).__name__
    kind, rest = m.group(1).strip().lower(), m.group(2)
    if kind == "parsing error" and "): " in rest:
        # "parse in function '<the input>(line): what'": what, without the function's quote
        detail = rest.rsplit("): ", 1)[1].strip()
        detail = detail.removesuffix("'")
    else:
        detail = rest.split(" in function ")[0]
    detail = " ".join(detail.split())[:200]
    if "!dt.empty()" in detail:
        detail += " (a matrix without OpenCV's dt key)"
    return f"{kind}: {detail}"


# ---------------------------------------------------------------- XML: OpenCV's or ViSP's

def _xml(raw: bytes, name: str, image_size) -> Calibration:
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        line, col = exc.position
        raise CalibrationFileError(name, f"not well-formed XML (line {line}, column {col + 1}): "
                                   f"{str(exc).split(':')[0]}") from None
    if root.tag == "opencv_storage":
        text = raw.decode("utf-8-sig", errors="replace")
        if not text.lstrip().startswith("<?xml"):
            text = '<?xml version="1.0"?>\n' + text  # OpenCV's parser wants the declaration
        return _opencv(text, name, "opencv-xml")
    if root.tag == "root":
        return _visp(root, name, image_size)
    raise CalibrationFileError(name, f"an XML file whose root is <{root.tag}>: neither OpenCV's "
                               "<opencv_storage> nor ViSP's <root><camera>")


def _visp(root: ET.Element, name: str, image_size) -> Calibration:
    fmt = "visp"
    cameras = root.findall("camera")
    if not cameras:
        raise _error(name, fmt, "no <camera> in <root>")
    found = [_visp_camera(cam, name, i) for i, cam in enumerate(cameras)]
    if len(found) > 1:
        listed = "; ".join(f"{n or '(no name)'} {w} x {h}" for n, w, h, _ in found)
        if image_size is None:
            raise _error(name, fmt, f"holds {len(found)} cameras ({listed}): keep one in the file")
        fitting = [c for c in found if (c[1], c[2]) == tuple(image_size)]
        if len(fitting) != 1:
            raise _error(name, fmt, f"holds {len(found)} cameras ({listed}), {len(fitting)} of them for "
                         f"{image_size[0]} x {image_size[1]} images: keep the one to use in the file")
        found = fitting
    camera_name, width, height, model = found[0]
    where = f"<camera> {camera_name!r}" if camera_name else "<camera>"
    kind = (model.findtext("type") or "").strip()
    params = {}
    wanted = ("px", "py", "u0", "v0") + (("kud", "kdu") if kind == VISP_WITH else ())
    for tag in wanted:
        text = model.findtext(tag)
        if text is None:
            raise _error(name, fmt, f"{where} <model> {kind} has no <{tag}>")
        try:
            params[tag] = float(text.strip())
        except ValueError:
            raise _error(name, fmt, f"{where} <model><{tag}> must be a number, got {text.strip()!r}") from None
        if not math.isfinite(params[tag]):
            raise _error(name, fmt, f"{where} <model><{tag}> holds a non-finite number ({text.strip()})")
    K = np.array([[params["px"], 0.0, params["u0"]], [0.0, params["py"], params["v0"]], [0.0, 0.0, 1.0]])
    # vpCameraParameters: u = u0 + px x (1 + kud r^2), r on the undistorted point: OpenCV's k1.
    D = np.array([params.get("kud", 0.0), 0.0, 0.0, 0.0, 0.0])
    return _calibration(name, fmt, width, height, K, D, None, camera_name)


def _visp_camera(cam: ET.Element, name: str, index: int):
    """(name, width, height, the <model> to read) of one <camera>."""
    fmt = "visp"
    camera_name = (cam.findtext("name") or "").strip()
    where = f"<camera> {camera_name!r}" if camera_name else f"<camera> {index + 1}"
    sizes = []
    for tag in ("image_width", "image_height"):
        text = cam.findtext(tag)
        if text is None:
            raise _error(name, fmt, f"{where} has no <{tag}> (the image size it was calibrated at)")
        sizes.append(_size(name, fmt, f"{where} <{tag}>", _number_text(text.strip())))
    models = {}
    for model in cam.findall("model"):
        models.setdefault((model.findtext("type") or "").strip(), model)
    if not models:
        raise _error(name, fmt, f"{where} has no <model>")
    for kind in (VISP_WITH, VISP_WITHOUT):
        if kind in models:
            return camera_name, sizes[0], sizes[1], models[kind]
    if VISP_FISHEYE in models:
        raise _error(name, fmt, f"{where}: the {VISP_FISHEYE} model (fisheye) is not modelled: vsrl's "
                     f"lens is Brown-Conrady; give a {VISP_WITH} or {VISP_WITHOUT} model")
    raise _error(name, fmt, f"{where}: unknown <model><type> {', '.join(map(repr, models))}; known: "
                 f"{VISP_WITHOUT}, {VISP_WITH}")


# ---------------------------------------------------------------- common checks

def _calibration(name: str, fmt: str, width: int, height: int, K: np.ndarray, D: np.ndarray,
                 model: str | None, camera_name: str) -> Calibration:
    _finite(name, fmt, "camera_matrix", K)
    fx, fy = K[0, 0], K[1, 1]
    if not (K[1, 0] == 0.0 and K[2, 0] == 0.0 and K[2, 1] == 0.0 and K[2, 2] == 1.0):
        raise _error(name, fmt, f"camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got "
                     f"{K.tolist()}")
    if abs(K[0, 1]) > 1e-9 * max(abs(fx), 1.0):
        raise _error(name, fmt, f"camera_matrix has skew {K[0, 1]:g} (entry [0][1]); vsrl's camera has "
                     "none (fx, fy, cx, cy only)")
    coefficients = _coefficients(name, fmt, D, model)
    try:
        intrinsics = Intrinsics(fx, fy, K[0, 2], K[1, 2], width, height)
    except ValueError as exc:
        raise _error(name, fmt, f"camera_matrix: {exc}") from None
    lens = Distortion(*coefficients)
    try:
        lens.check_folds(intrinsics)
    except _checks.SettingError as exc:
        raise _error(name, fmt, f"distortion_coefficients {exc.requirement}") from None
    return Calibration(intrinsics, lens, fmt, camera_name)


def _coefficients(name: str, fmt: str, D: np.ndarray, model: str | None) -> np.ndarray:
    """(k1, k2, p1, p2, k3) of a file's distortion coefficients under its distortion_model."""
    D = np.asarray(D, dtype=float).ravel()
    _finite(name, fmt, "distortion_coefficients", D)
    n = D.size
    if model in ("plumb_bob", None) and n == 0:
        return np.zeros(5)  # a camera_info without distortion
    if model == "plumb_bob":
        if n not in (4, 5):
            raise _error(name, fmt, f"distortion_model plumb_bob has 5 coefficients (k1 k2 p1 p2 k3), "
                         f"distortion_coefficients holds {n}")
    elif model == "rational_polynomial":
        if n != 8:
            raise _error(name, fmt, "distortion_model rational_polynomial has 8 coefficients "
                         f"(k1 k2 p1 p2 k3 k4 k5 k6), distortion_coefficients holds {n}")
    elif model is None:
        if n not in OPENCV_COUNTS:
            raise _error(name, fmt, f"distortion_coefficients holds {n} value{'s' if n != 1 else ''}; "
                         "OpenCV's models have 4, 5, 8, 12 or 14 (at least 4: k1 k2 p1 p2 [k3 ...])")
    else:
        hint = " (a fisheye model)" if model in ("equidistant", "fisheye", "kannala_brandt") else ""
        raise _error(name, fmt, f"distortion_model {model!r}{hint} is not modelled: vsrl's lens is "
                     "Brown-Conrady, plumb_bob (k1 k2 p1 p2 k3) or rational_polynomial with "
                     "k4 = k5 = k6 = 0")
    extra = D[5:]
    if np.any(extra != 0.0):
        named = ", ".join(f"{EXTRA_NAMES[i]} = {v:g}" for i, v in enumerate(extra) if v != 0.0)
        raise _error(name, fmt, f"distortion coefficients past k3 are not modelled ({named}): vsrl's "
                     "lens has k1 k2 p1 p2 k3; calibrate without the rational, thin-prism or tilted "
                     "models")
    out = np.zeros(5)
    out[:min(n, 5)] = D[:5]
    return out
