"""vsrl.ros.messages (numpy <-> ROS messages) and the sim's command guard: no DDS is started."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")

from vsrl.ros import messages as m
from vsrl.ros.sim_node import check_command
from vsrl.vision.camera import Intrinsics
from vsrl.vision.lens import Distortion

K = Intrinsics(fu=579.4, fv=579.4, u0=319.5, v0=239.5, width=640, height=480)


def _image(shape=(480, 640, 3), seed=0):
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8"])
def test_colour_images_round_trip(encoding):
    image = _image()
    msg = m.image_msg(image, "cam", 2.5, encoding)
    assert (msg.width, msg.height, msg.step, msg.encoding) == (640, 480, 1920, encoding)
    assert m.seconds(msg.header.stamp) == 2.5 and msg.header.frame_id == "cam"
    np.testing.assert_array_equal(m.image_array(msg, expect_size=(640, 480)), image)


def test_a_reused_image_message_takes_the_new_pixels_and_stamp_in_place():
    first = m.image_msg(_image(seed=1), "cam", 1.0)
    again = m.image_msg(_image(seed=2), "cam", 2.0, reuse=first)
    assert again is first and m.seconds(again.header.stamp) == 2.0
    np.testing.assert_array_equal(m.image_array(again), _image(seed=2))
    from rclpy.serialization import deserialize_message, serialize_message

    sent = deserialize_message(serialize_message(again), type(again))
    np.testing.assert_array_equal(m.image_array(sent), _image(seed=2))
    # another size or encoding: a message of its own, the old one untouched
    small = m.image_msg(_image((10, 12, 3), seed=3), "cam", 3.0, reuse=first)
    assert small is not first and (small.width, small.height) == (12, 10)
    mono = m.image_msg(_image((480, 640), seed=4), "cam", 4.0, reuse=first)
    assert mono is not first and mono.encoding == "mono8"
    np.testing.assert_array_equal(m.image_array(first), _image(seed=2))


def test_mono8_is_luma_and_round_trips():
    grey = _image((480, 640))
    np.testing.assert_array_equal(m.image_array(m.image_msg(grey, "c", 0.0)), grey)
    white = np.full((4, 5, 3), 255, np.uint8)
    np.testing.assert_array_equal(m.image_array(m.image_msg(white, "c", 0.0, "mono8")), 255)


def test_padded_rows_are_read():
    image = _image((3, 4, 3))
    msg = m.image_msg(image, "c", 0.0)
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(3, 12)
    msg.step = 16
    msg.data = np.hstack([rows, np.zeros((3, 4), np.uint8)]).tobytes()
    np.testing.assert_array_equal(m.image_array(msg), image)


@pytest.mark.parametrize("change, words", [
    ({"encoding": "16UC1"}, "encoding"),
    ({"width": 0}, "empty"),
    ({"data": b""}, "needs"),
    ({"step": 10}, "shorter than a row"),
])
def test_malformed_images_raise(change, words):
    msg = m.image_msg(_image((4, 5, 3)), "c", 0.0)
    for key, value in change.items():
        setattr(msg, key, value)
    with pytest.raises(m.MessageError, match=words):
        m.image_array(msg)


def test_image_size_mismatch_raises():
    with pytest.raises(m.MessageError, match="expected 640 x 480"):
        m.image_array(m.image_msg(_image((120, 160, 3)), "c", 0.0), expect_size=(640, 480))


@pytest.mark.parametrize("lens", [None, Distortion(k1=-0.1, k2=0.02, p1=0.001, p2=-0.002, k3=0.0)])
def test_camera_info_round_trip(lens):
    msg = m.camera_info_msg(K, lens, "cam_optical_frame", 1.0)
    assert msg.distortion_model == "plumb_bob" and list(msg.k) == [579.4, 0, 319.5, 0, 579.4, 239.5, 0, 0, 1]
    assert list(msg.p)[:3] == [579.4, 0.0, 319.5] and list(msg.p)[3] == 0.0
    assert m.camera_model(msg) == (K, lens)


def test_camera_info_with_skew_or_nan_raises():
    msg = m.camera_info_msg(K, None, "c", 0.0)
    msg.k[1] = 1.0
    with pytest.raises(m.MessageError, match="skew"):
        m.camera_model(msg)
    msg = m.camera_info_msg(K, None, "c", 0.0)
    msg.k[0] = math.nan
    with pytest.raises(m.MessageError, match="finite"):
        m.camera_model(msg)


def test_transforms_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = rng.normal(size=4)
        M = np.eye(4)
        M[:3, :3] = m.rotation_from_quaternion(q)
        M[:3, 3] = rng.normal(size=3)
        msg = m.transform_msg(M, "world", "cam", 0.0)
        np.testing.assert_allclose(m.transform_matrix(msg), M, atol=1e-12)
        r = msg.transform.rotation
        assert r.w >= 0 and abs(r.x ** 2 + r.y ** 2 + r.z ** 2 + r.w ** 2 - 1) < 1e-12
    # a half turn about x (MuJoCo camera -> optical frame): the w = 0 branch
    M = np.diag([1.0, -1.0, -1.0, 1.0])
    np.testing.assert_allclose(m.transform_matrix(m.transform_msg(M, "a", "b", 0.0)), M, atol=1e-15)


def test_twist_and_stamps():
    v = np.array([0.1, -0.2, 0.3, 0.01, -0.02, 0.03])
    np.testing.assert_array_equal(m.twist_array(m.twist_msg(v, "c", 0.0)), v)
    t = m.stamp(12.000000001)
    assert (t.sec, t.nanosec) == (12, 1)
    with pytest.raises(ValueError):
        m.stamp(-1.0)


@pytest.mark.parametrize("twist, frame, words", [
    ([math.nan, 0, 0, 0, 0, 0], "", "non-finite"),
    ([0, 0, math.inf, 0, 0, 0], "", "non-finite"),
    ([2.0, 0, 0, 0, 0, 0], "", "linear speed"),
    ([0, 0, 0, 0, 0, 4.0], "", "angular speed"),
    ([0.1, 0, 0, 0, 0, 0], "tool0", "frame"),
])
def test_command_guard_refuses(twist, frame, words):
    assert words in check_command(np.array(twist, float), frame, 1.0, 3.0)


def test_command_guard_accepts_optical_frame_twists():
    assert check_command(np.full(6, 0.1), "", 1.0, 3.0) is None
    assert check_command(np.full(6, 0.1), "wrist_camera_optical_frame", 1.0, 3.0) is None
