"""Faults over ROS (issue 25, point 4; docs/ros.md "Faults"): each ends in a clear log line and a
zero twist, never a traceback or a moving arm.

One lockstep sim (6.3, exact features) serves the whole file. The servo's input faults are fed by
this test process acting as the camera: it takes one real observation from the sim (image, camera
pose, camera_info) and republishes it, stamped 1, 2, 3, ..., on topics of its own (/fault/...),
with the faults mixed in, to a servo node whose topics point there. So exactly what reaches the
servo is known, and its twists (on /fault/twist) move nothing. Then the sim's own faults: refused
commands (NaN, infinite, too fast) leave the arm where it was, and the sim killed mid-run (SIGKILL)
under a servo: the servo's watchdog publishes a zero twist and ends the run (stale_images, exit 3);
the restarted sim comes up at the start pose, at rest.

Every node is started with vsrl.ros.network.subprocess_environment; every socket of every node,
and of this process, is read from /proc and must be bound to loopback.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from loopback_sockets import unique_domain_id, violations

from vsrl.ros import network

# The tests of this file share the sim and the fake camera's servo, in file order.
pytestmark = pytest.mark.xdist_group("ros_faults")

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "tasks" / "6_3_ibvs.toml"
SEED = 3
SETTINGS = ["--set", 'features.source="exact"', "--set", 'run.rerun="off"', "--seed", str(SEED)]
#: the servo's watchdog [s]: long enough for a loaded machine's round trip, short for the test.
STALE = 4.0
#: an image this late [s] (below STALE) is still an iteration.
LATE = 1.5
FAULT = {"image": "/fault/image_raw", "info": "/fault/camera_info", "pose": "/fault/camera_pose",
         "joints": "/fault/joint_states", "twist": "/fault/twist"}


class Proc:
    """A node in a subprocess, its output (stdout + stderr) collected by a thread."""

    def __init__(self, argv, domain_id):
        self.popen = subprocess.Popen(
            [sys.executable, "-m", "vsrl.ros", *argv, "--domain-id", str(domain_id)], cwd=ROOT,
            env=network.subprocess_environment(domain_id), stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.popen.stdout:
            self.lines.append(line)

    @property
    def log(self) -> str:
        return "".join(self.lines)

    def expect(self, text: str, timeout=30.0) -> None:
        """Wait until ``text`` is in the output (a log line crosses a pipe and a thread)."""
        deadline = time.monotonic() + timeout
        while text not in self.log:
            assert time.monotonic() < deadline, f"{text!r} not in:\n{self.log}"
            time.sleep(0.02)

    def wait(self, timeout=60) -> int:
        rc = self.popen.wait(timeout=timeout)
        self._reader.join(timeout=10)
        return rc

    def assert_loopback(self):
        assert self.popen.poll() is None, self.log
        assert violations(self.popen.pid) == [], self.log

    def stop(self):
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.popen.kill()
        self.wait()


def start_sim(domain_id) -> Proc:
    return Proc(["sim", str(TASK), *SETTINGS], domain_id)


class Client:
    """This process's ROS side: the sim's observations, the servo's twists, and the publishers
    of the fake camera and of raw commands to the sim."""

    def __init__(self, domain_id):
        rclpy = network.import_rclpy()
        from geometry_msgs.msg import TransformStamped, TwistStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from vsrl.ros import topics

        self.Trigger = Trigger
        self.context = network.new_context(domain_id)
        self.node = rclpy.create_node(f"vsrl_fault_client_{domain_id}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        latched = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.got = {name: [] for name in ("image", "info", "pose", "status", "twist", "fault_twist")}
        sub, self.subs = self.node.create_subscription, {}
        for name, kind, topic, qos in (
                ("image", Image, topics.IMAGE, latched), ("info", CameraInfo, topics.CAMERA_INFO, latched),
                ("pose", TransformStamped, topics.CAMERA_POSE, latched),
                ("status", String, topics.SIM_STATUS, latched),
                ("twist", TwistStamped, topics.TWIST_COMMAND, reliable),
                ("fault_twist", TwistStamped, FAULT["twist"], reliable)):
            self.subs[name] = sub(kind, topic, lambda msg, name=name: self.got[name].append(msg),
                                  qos)
        pub = self.node.create_publisher
        self.command = pub(TwistStamped, topics.TWIST_COMMAND, 10)
        self.fake = {"image": pub(Image, FAULT["image"], latched),
                     "info": pub(CameraInfo, FAULT["info"], latched),
                     "pose": pub(TransformStamped, FAULT["pose"], latched)}
        self.reset_client = self.node.create_client(Trigger, topics.SIM_RESET)

    def spin_until(self, predicate, timeout=60.0, procs=()):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, {k: len(v) for k, v in self.got.items()}
            for proc in procs:
                assert proc.popen.poll() is None, proc.log
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def reset_sim(self, procs=()):
        assert self.reset_client.wait_for_service(timeout_sec=60)
        n = len(self.got["pose"])
        future = self.reset_client.call_async(self.Trigger.Request())
        self.spin_until(future.done, procs=procs)
        assert future.result().success
        self.spin_until(lambda: len(self.got["pose"]) > n and len(self.got["image"]) > 0,
                        procs=procs)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture(scope="module")
def ros():
    """(domain id, the sim, the client), shared by the file's tests; a test that replaces the
    sim stores the new one in ``ros["sim"]``."""
    domain_id = unique_domain_id()
    state = {"domain": domain_id, "sim": start_sim(domain_id)}
    state["client"] = Client(domain_id)
    try:
        got = state["client"].got
        state["client"].spin_until(lambda: all(got[k] for k in ("image", "pose", "info")),
                                   procs=[state["sim"]])
        yield state
    finally:
        state["client"].close()
        state["sim"].stop()
        for proc in state.get("servos", []):
            proc.stop()


def _zero(msg) -> bool:
    from vsrl.ros import messages

    return np.array_equal(messages.twist_array(msg), np.zeros(6))


def _stamp(msg) -> float:
    from vsrl.ros import messages

    return messages.seconds(msg.header.stamp)


class FakeCamera:
    """Republishes one real observation of the sim, a new stamp per frame, to the servo."""

    def __init__(self, client):
        from vsrl.ros import messages

        self.client, self.m = client, messages
        self.image = messages.image_array(client.got["image"][-1])
        self.pose = messages.transform_matrix(client.got["pose"][-1])
        self.info = client.got["info"][-1]
        self.stamp = 0
        self.good = self.refused = 0  # frames sent that are / are not iterations

    def publish_info(self, width=None, height=None):
        info = self.m.camera_info_msg(*self._model(), self.info.header.frame_id, 0.0)
        info.width = width or info.width
        info.height = height or info.height
        self.client.fake["info"].publish(info)

    def _model(self):
        return self.m.camera_model(self.info)

    def frame(self, image_msg=None, servo=None):
        """Publish the pose and an image (the real one, or ``image_msg``) at the next stamp;
        the servo's twist for that stamp."""
        from vsrl.ros import topics

        self.stamp += 1
        t = float(self.stamp)
        self.client.fake["pose"].publish(
            self.m.transform_msg(self.pose, topics.WORLD_FRAME, topics.OPTICAL_FRAME, t))
        if image_msg is None:
            image_msg = self.m.image_msg(self.image, topics.OPTICAL_FRAME, t)
        image_msg.header.stamp = self.m.stamp(t)
        self.client.fake["image"].publish(image_msg)
        twists = self.client.got["fault_twist"]
        self.client.spin_until(lambda: any(_stamp(m) == t for m in twists),
                               procs=[servo] if servo else ())
        return next(m for m in twists if _stamp(m) == t)


@pytest.fixture(scope="module")
def camera(ros, tmp_path_factory):
    """A servo node on the fake camera's topics (its watchdog at STALE s), and the camera."""
    client = ros["client"]
    ros["out"] = tmp_path_factory.mktemp("fake_camera_servo")
    servo = Proc(["servo", str(TASK), *SETTINGS, "--no-figures", "--out", str(ros["out"]),
                  "--stale-timeout", str(STALE), "--image-topic", FAULT["image"],
                  "--camera-info-topic", FAULT["info"], "--camera-pose-topic", FAULT["pose"],
                  "--joint-states-topic", FAULT["joints"], "--command-topic", FAULT["twist"]],
                 ros["domain"])
    ros.setdefault("servos", []).append(servo)
    cam = FakeCamera(client)
    # Wait until the servo's subscriptions match the fake camera's publishers.
    client.spin_until(lambda: all(p.get_subscription_count() > 0 for p in client.fake.values())
                      and client.subs["fault_twist"].get_publisher_count() > 0, procs=[servo])
    cam.publish_info()
    return servo, cam


def test_a_late_image_within_the_timeout_is_an_iteration(ros, camera):
    servo, cam = camera
    first = cam.frame(servo=servo)
    assert not _zero(first)  # IBVS from the start pose: the camera must move
    ros["client"].spin_for(LATE)  # late, but below the watchdog's STALE
    assert not _zero(cam.frame(servo=servo))
    cam.good += 2
    servo.assert_loopback()
    ros["sim"].assert_loopback()
    assert violations(os.getpid()) == []


@pytest.mark.parametrize("fault", ["encoding", "size", "empty"])
def test_a_malformed_image_is_refused_with_a_zero_twist(ros, camera, fault):
    from vsrl.ros import messages, topics

    servo, cam = camera
    msg = messages.image_msg(cam.image, topics.OPTICAL_FRAME, 0.0)
    if fault == "encoding":
        msg.encoding = "yuv422"
        expected = "image encoding 'yuv422'"
    elif fault == "size":
        msg = messages.image_msg(cam.image[::2, ::2].copy(), topics.OPTICAL_FRAME, 0.0)
        expected = "the image is 320 x 240"  # camera_info says 640 x 480
    else:
        msg.data = b""
        expected = "image data has 0 B"
    twist = cam.frame(msg, servo=servo)
    cam.refused += 1
    assert _zero(twist)
    assert not _zero(cam.frame(servo=servo))  # the next good image: servoing goes on
    cam.good += 1
    servo.expect("image refused, zero twist: ")
    servo.expect(expected)
    assert "Traceback" not in servo.log


def test_camera_info_disagreeing_with_the_image_is_a_zero_twist(ros, camera):
    servo, cam = camera
    cam.publish_info(width=320, height=240)
    # camera_info and images travel on different topics: good frames until the new info is in
    for _ in range(20):
        twist = cam.frame(servo=servo)
        if _zero(twist):
            break
        cam.good += 1
    assert _zero(twist)
    cam.refused += 1
    assert _zero(cam.frame(servo=servo))  # every image, while the info disagrees
    cam.refused += 1
    servo.expect("camera_info says 320 x 240, the image is 640 x 480")
    cam.publish_info()
    for _ in range(20):
        twist = cam.frame(servo=servo)
        if not _zero(twist):
            break
        cam.refused += 1
    assert not _zero(twist)  # agreeing again: servoing goes on
    cam.good += 1
    assert "Traceback" not in servo.log


def test_dropped_images_stop_the_servo_with_a_zero_twist(ros, camera):
    """No image for STALE s: the watchdog's error line, a zero twist, status stale_images and
    exit 3; refused images were not iterations."""
    servo, cam = camera
    client = ros["client"]
    n = len(client.got["fault_twist"])
    rc = servo.wait(timeout=60)
    assert rc == 3, servo.log
    client.spin_until(lambda: len(client.got["fault_twist"]) > n)
    client.spin_for(0.3)
    assert _zero(client.got["fault_twist"][-1])
    servo.expect(f"watchdog: no usable image for {STALE:g} s (stale): zero twist, stopping")
    assert "Traceback" not in servo.log
    summary = json.loads((ros["out"] / "summary.json").read_text())
    assert summary["status"] == "stale_images"
    assert summary["iterations"] == cam.good > 0
    assert summary["images_refused"] == cam.refused > 0


def test_nan_infinite_and_too_fast_commands_are_refused_and_the_arm_stays(ros):
    from vsrl.ros import messages, topics

    client, sim = ros["client"], ros["sim"]
    client.reset_sim(procs=[sim])  # at rest: a zero twist moves nothing
    for twist in ([float("nan"), 0, 0, 0, 0, 0], [0, 0, 0, 0, float("inf"), 0],
                  [2.0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 10.0]):
        before = messages.transform_matrix(client.got["pose"][-1])
        n = {k: len(client.got[k]) for k in ("pose", "image")}
        client.command.publish(messages.twist_msg(twist, topics.OPTICAL_FRAME, 0.0))
        # lockstep: the refused command is still an iteration (a zero twist), so one observation
        client.spin_until(lambda n=n: all(len(client.got[k]) > n[k] for k in n), procs=[sim])
        np.testing.assert_array_equal(messages.transform_matrix(client.got["pose"][-1]), before)
    sim.expect("command refused, zero twist instead: non-finite twist")
    sim.expect("linear speed 2 m/s exceeds max_linear_speed 1")
    sim.expect("angular speed 10 rad/s exceeds max_angular_speed 3")
    assert "Traceback" not in sim.log
    sim.assert_loopback()


def test_sim_killed_mid_run_and_restarted_the_servo_stops_with_a_zero_twist(ros, tmp_path):
    """Chosen behaviour: the servo does not resume on a restarted robot (a new episode at its
    reset pose, its clock back at 0): the image stamp that goes back ends the run
    (robot_restarted, exit 3) with a zero twist, and the restarted arm stays at its start. (A
    robot that stays down is the watchdog's stale_images, as in the dropped-images test.)"""
    from vsrl.ros import messages

    client, sim = ros["client"], ros["sim"]
    client.reset_sim(procs=[sim])
    start = messages.transform_matrix(client.got["pose"][-1])
    n = len(client.got["twist"])
    servo = Proc(["servo", str(TASK), *SETTINGS, "--no-figures", "--out", str(tmp_path),
                  "--stale-timeout", "120"], ros["domain"])  # the restart comes well before
    ros["servos"].append(servo)
    # a few iterations of IBVS at the paper's gain (thousands to converge): mid-run
    client.spin_until(lambda: len(client.got["twist"]) >= n + 3, procs=[servo, sim])
    servo.assert_loopback()
    sim.popen.kill()
    sim.wait()
    assert not _zero(client.got["twist"][-1])
    m = len(client.got["pose"])
    ros["sim"] = sim = start_sim(ros["domain"])
    rc = servo.wait(timeout=120)
    assert rc == 3, servo.log
    servo.expect("the robot restarted: zero twist, stopping")
    assert "Traceback" not in servo.log
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "robot_restarted" and summary["iterations"] >= 3
    client.spin_until(lambda: len(client.got["pose"]) > m, procs=[sim])
    client.spin_for(0.5)
    assert _zero(client.got["twist"][-1])
    # the restarted arm got zero twists only: still at the start pose
    np.testing.assert_allclose(messages.transform_matrix(client.got["pose"][-1]), start,
                               atol=1e-9, rtol=0)
    sim.assert_loopback()
    assert "Traceback" not in sim.log
