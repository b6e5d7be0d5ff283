"""numpy <-> ROS 2 message conversions: images, camera info, twists, poses, stamps.

Pure functions over message objects (no node, no DDS): importing this module imports the
message packages (sensor_msgs, geometry_msgs, builtin_interfaces) but neither initialises rclpy
nor opens a socket. Conventions follow ROS (REP 103/105, sensor_msgs docs): images row-major,
``step`` bytes per row; CameraInfo's K is row-major 3 x 3, D is (k1, k2, p1, p2, k3) for the
"plumb_bob" model, P = [K | 0] for a monocular camera; twists are [vx, vy, vz, wx, wy, wz] in
m/s and rad/s in the message's header frame (vsrl's optical frame: x right, y down, z forward).

Every reader validates what a real driver might get wrong and raises :class:`MessageError`
(a ValueError) with a sentence saying what: wrong encoding, wrong size, short data, non-finite
numbers.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (
    Point32,
    PolygonStamped,
    Transform,
    TransformStamped,
    TwistStamped,
)
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from vsrl.vision.camera import Intrinsics
from vsrl.vision.lens import Distortion

#: encodings vsrl publishes and reads -> channels per pixel (8 bits each).
ENCODINGS = {"rgb8": 3, "bgr8": 3, "mono8": 1}


class MessageError(ValueError):
    """A message that cannot be used as it is (the text says why)."""


# -- time ----------------------------------------------------------------------------------
def stamp(seconds: float) -> Time:
    """builtin_interfaces/Time of ``seconds`` (>= 0), rounded to the nanosecond."""
    total = round(float(seconds) * 1e9)
    if total < 0:
        raise ValueError(f"a stamp must be >= 0 s, got {seconds!r}")
    return Time(sec=total // 1_000_000_000, nanosec=total % 1_000_000_000)


def seconds(time: Time) -> float:
    """Seconds of a builtin_interfaces/Time (or a header's stamp)."""
    return time.sec + time.nanosec * 1e-9


def header(frame_id: str, seconds_: float) -> Header:
    return Header(stamp=stamp(seconds_), frame_id=frame_id)


# -- images --------------------------------------------------------------------------------
def image_msg(image: np.ndarray, frame_id: str, seconds_: float, encoding: str | None = None,
              reuse: Image | None = None) -> Image:
    """sensor_msgs/Image of an (H, W, 3) rgb (or (H, W) grey) uint8 array.

    encoding: "rgb8" / "bgr8" for 3 channels (default rgb8), "mono8" for 1 (default for 2-D
    arrays); a 3-channel array asked for "mono8" is converted with ITU-R 601 luma weights.
    reuse: a message this function returned before; when its size and encoding match, the
    pixels are copied into its buffer and it is returned (a fresh 0.9 MB buffer per 640 x 480
    frame costs ~1 ms or more, the copy ~0.05 ms). Only for a publisher's own message: rclpy's
    publish serialises before it returns, so the message is free again right after.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise MessageError(f"image must be uint8, got {image.dtype}")
    if encoding is None:
        encoding = "mono8" if image.ndim == 2 else "rgb8"
    if encoding not in ENCODINGS:
        raise MessageError(f"unsupported encoding {encoding!r} (use one of {sorted(ENCODINGS)})")
    if encoding == "mono8" and image.ndim == 3:
        luma = image[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
        image = np.clip(np.rint(luma), 0, 255).astype(np.uint8)
    if encoding == "bgr8" and image.ndim == 3:
        image = image[..., ::-1]
    channels = ENCODINGS[encoding]
    if image.ndim != (2 if channels == 1 else 3) or (channels == 3 and image.shape[2] != 3):
        raise MessageError(f"a {encoding} image needs shape (H, W{', 3' if channels == 3 else ''}),"
                           f" got {image.shape}")
    height, width = image.shape[:2]
    if (reuse is not None and (reuse.height, reuse.width, reuse.encoding) == (height, width, encoding)
            and len(reuse.data) == image.size):
        np.copyto(np.frombuffer(reuse.data, np.uint8).reshape(image.shape), image)
        reuse.header = header(frame_id, seconds_)
        return reuse
    msg = Image(header=header(frame_id, seconds_), height=height, width=width,
                encoding=encoding, is_bigendian=0, step=width * channels)
    msg.data = np.ascontiguousarray(image).tobytes()
    return msg


def image_array(msg: Image, expect_size: tuple[int, int] | None = None) -> np.ndarray:
    """The pixels of a sensor_msgs/Image: (H, W, 3) uint8 rgb for rgb8 / bgr8 (bgr is turned
    to rgb), (H, W) uint8 for mono8.

    expect_size: (width, height) the caller needs (e.g. from camera_info); a mismatch raises.
    Raises MessageError for an unknown encoding, an empty image, a ``step`` shorter than a row or
    data shorter than ``step * height``.
    """
    if msg.encoding not in ENCODINGS:
        raise MessageError(f"image encoding {msg.encoding!r} is not one of {sorted(ENCODINGS)}")
    width, height, channels = int(msg.width), int(msg.height), ENCODINGS[msg.encoding]
    if width == 0 or height == 0:
        raise MessageError(f"empty image ({width} x {height})")
    if expect_size is not None and (width, height) != tuple(expect_size):
        raise MessageError(f"image is {width} x {height}, expected {expect_size[0]} x {expect_size[1]}")
    row = width * channels
    step = int(msg.step)
    if step < row:
        raise MessageError(f"image step {step} B is shorter than a row ({row} B)")
    data = msg.data
    buffer = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.view(np.uint8)
    if buffer.size < step * height:
        raise MessageError(f"image data has {buffer.size} B, {width} x {height} {msg.encoding} "
                           f"needs {step * height}")
    rows = buffer[:step * height].reshape(height, step)[:, :row]
    if channels == 1:
        return rows.reshape(height, width)
    pixels = rows.reshape(height, width, 3)
    return pixels[..., ::-1] if msg.encoding == "bgr8" else pixels


# -- camera info ---------------------------------------------------------------------------
def camera_info_msg(intrinsics: Intrinsics, lens: Distortion | None, frame_id: str,
                    seconds_: float) -> CameraInfo:
    """sensor_msgs/CameraInfo of vsrl's pinhole (Eq 6: u = u0 + fu x/z, v = v0 + fv y/z) and lens.

    K = [[fu, 0, u0], [0, fv, v0], [0, 0, 1]], D = (k1, k2, p1, p2, k3) "plumb_bob" (zeros for an
    ideal lens), R = I, P = [K | 0]. vsrl's pixel centres sit at integer indices, as in ROS/OpenCV,
    so u0, v0 go over unchanged.
    """
    K = intrinsics
    k = [K.fu, 0.0, K.u0, 0.0, K.fv, K.v0, 0.0, 0.0, 1.0]
    d = [0.0] * 5 if lens is None else [float(c) for c in lens.coefficients]
    return CameraInfo(header=header(frame_id, seconds_), height=K.height, width=K.width,
                      distortion_model="plumb_bob", d=d, k=k,
                      r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                      p=[K.fu, 0.0, K.u0, 0.0, 0.0, K.fv, K.v0, 0.0, 0.0, 0.0, 1.0, 0.0])


def camera_model(msg: CameraInfo) -> tuple[Intrinsics, Distortion | None]:
    """(Intrinsics, lens or None) of a sensor_msgs/CameraInfo (plumb_bob or no distortion).

    Raises MessageError for a zero size, a non-finite / non-positive focal length, skew, or a
    distortion model other than plumb_bob / rational_polynomial with only 5 used terms.
    """
    k = np.asarray(msg.k, dtype=float)
    if k.shape != (9,) or not np.all(np.isfinite(k)):
        raise MessageError(f"camera_info K must be 9 finite numbers, got {list(msg.k)}")
    if k[1] != 0.0 or k[3] != 0.0 or k[6:].tolist() != [0.0, 0.0, 1.0]:
        raise MessageError(f"camera_info K is not a skew-free pinhole: {k.tolist()}")
    try:
        intrinsics = Intrinsics(fu=k[0], fv=k[4], u0=k[2], v0=k[5], width=int(msg.width),
                                height=int(msg.height))
    except ValueError as err:
        raise MessageError(f"camera_info: {err}") from None
    d = [float(c) for c in msg.d]
    if not all(math.isfinite(c) for c in d):
        raise MessageError(f"camera_info D has non-finite values: {d}")
    if not any(d):
        return intrinsics, None
    if msg.distortion_model != "plumb_bob" or len(d) != 5:
        raise MessageError(f"camera_info distortion {msg.distortion_model!r} with {len(d)} "
                           "coefficients: vsrl reads plumb_bob (k1, k2, p1, p2, k3)")
    return intrinsics, Distortion(*d)


# -- twists and poses ----------------------------------------------------------------------
def twist_msg(twist: np.ndarray, frame_id: str, seconds_: float) -> TwistStamped:
    """geometry_msgs/TwistStamped of [vx, vy, vz, wx, wy, wz] (m/s, rad/s) in ``frame_id``."""
    v = np.asarray(twist, dtype=float).reshape(6)
    msg = TwistStamped(header=header(frame_id, seconds_))
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(x) for x in v[:3])
    msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = (float(x) for x in v[3:])
    return msg


def twist_array(msg: TwistStamped) -> np.ndarray:
    """[vx, vy, vz, wx, wy, wz] (6,) of a TwistStamped (no check: see the sim's command guard)."""
    t = msg.twist
    return np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z])


def quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3 x 3 rotation matrix (Shepperd's method:
    pivot on the largest diagonal term so no branch divides by a small number)."""
    R = np.asarray(R, dtype=float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rotation_from_quaternion(q_xyzw) -> np.ndarray:
    """3 x 3 rotation of a quaternion (x, y, z, w) (normalised first)."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def transform_msg(aMb: np.ndarray, parent: str, child: str, seconds_: float) -> TransformStamped:
    """geometry_msgs/TransformStamped of the pose ``aMb`` (4, 4) of frame ``child`` (b) in
    ``parent`` (a), as tf publishes it (translation in m, rotation as a unit quaternion)."""
    aMb = np.asarray(aMb, dtype=float)
    msg = TransformStamped(header=header(parent, seconds_), child_frame_id=child)
    msg.transform = Transform()
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (
        float(x) for x in aMb[:3, 3])
    q = quaternion_xyzw(aMb[:3, :3])
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = (float(x) for x in q)
    return msg


def transform_matrix(msg: TransformStamped) -> np.ndarray:
    """aMb (4, 4) of a TransformStamped (header.frame_id = a, child_frame_id = b)."""
    t, r = msg.transform.translation, msg.transform.rotation
    M = np.eye(4)
    M[:3, :3] = rotation_from_quaternion([r.x, r.y, r.z, r.w])
    M[:3, 3] = [t.x, t.y, t.z]
    return M


def polygon_msg(uv: np.ndarray, frame_id: str, seconds_: float) -> PolygonStamped:
    """geometry_msgs/PolygonStamped of pixel points uv (N, 2) (x = u, y = v, z = 0; NaN kept)."""
    msg = PolygonStamped(header=header(frame_id, seconds_))
    msg.polygon.points = [Point32(x=float(u), y=float(v), z=0.0) for u, v in np.asarray(uv, float)]
    return msg
