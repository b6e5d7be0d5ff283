"""`python -m vsrl.ros sim`: the task's scene as a ROS 2 robot, driven over loopback.

The sim runs in a subprocess (through vsrl.ros.network, the loopback profile); this test process
is the client (also through network.init). Lockstep with exact features: N twists give N + 1
images / camera_info / joint_states / camera poses, and the poses equal ServoEnv's in-process
trajectory for the same twists and seed. Then the reset service, a refused NaN command, the
sockets (loopback only) and SIGTERM (exit 0).
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from loopback_sockets import unique_domain_id, violations

from vsrl.ros import network

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "tasks" / "6_3_ibvs.toml"
OVERRIDES = ['features.source="exact"']
SEED = 3
#: twists [m/s, rad/s] in the optical frame, small enough to keep the target in view.
TWISTS = np.array([[0.01, 0.0, 0.02, 0.0, 0.0, 0.01],
                   [0.0, -0.01, 0.01, 0.01, 0.0, 0.0],
                   [-0.01, 0.01, 0.0, 0.0, -0.01, 0.0]])


def _in_process_poses(overrides, seed, twists):
    """wMc after the reset and after each twist, from ServoEnv in this process."""
    from vsrl.servo.config import load_text
    from vsrl.servo.env import ServoEnv

    cfg = load_text(TASK.read_text(), str(TASK), list(overrides) + [f"run.seed={seed}"])
    env = ServoEnv(cfg, str(TASK))
    try:
        step = env.reset(seed=seed)
        poses, joints = [env.task.wMo @ step.camera_pose], [step.joint_positions]
        for twist in twists:
            step = env.step(twist)
            poses.append(env.task.wMo @ step.camera_pose)
            joints.append(step.joint_positions)
        return np.array(poses), np.array(joints), (env.intrinsics, env.lens)
    finally:
        env.close()


class Client:
    """The test's ROS side: collects what the sim publishes, sends twists, calls reset."""

    def __init__(self, domain_id: int):
        rclpy = network.import_rclpy()
        from rclpy.executors import SingleThreadedExecutor

        self.context = network.new_context(domain_id)  # its own: each test's sim has a domain
        from geometry_msgs.msg import TransformStamped, TwistStamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from std_srvs.srv import Trigger

        from vsrl.ros import topics

        self.rclpy, self.Trigger = rclpy, Trigger
        self.node = rclpy.create_node(f"vsrl_test_client_{domain_id}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.got = {name: [] for name in ("image", "info", "joints", "pose", "clock")}
        for name, kind, topic in (("image", Image, topics.IMAGE), ("info", CameraInfo, topics.CAMERA_INFO),
                                  ("joints", JointState, topics.JOINT_STATES),
                                  ("pose", TransformStamped, topics.CAMERA_POSE)):
            self.node.create_subscription(kind, topic, self.got[name].append, latched)
        self.clock_sub = self.node.create_subscription(Clock, topics.CLOCK,
                                                       self.got["clock"].append, 10)
        self.pub = self.node.create_publisher(TwistStamped, topics.TWIST_COMMAND, 10)
        self.reset_client = self.node.create_client(Trigger, topics.SIM_RESET)
        #: the twists the sim applied since its start (a refused one as zero), in order.
        self.sent = []

    def spin_until(self, predicate, timeout=60.0):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, {k: len(v) for k, v in self.got.items()}
            assert self.sim.poll() is None, self.sim.communicate()[0]
            self.executor.spin_once(timeout_sec=0.05)

    def linked(self):
        """The volatile topics are matched both ways we can see: a twist published now reaches
        the sim's subscription (this writer knows that reader), and this /clock reader knows
        the sim's writer. Before that, DDS drops volatile samples instead of queueing them."""
        return lambda: (self.pub.get_subscription_count() >= 1
                        and self.clock_sub.get_publisher_count() >= 1)

    def counts_reach(self, n):
        return lambda: all(len(self.got[k]) >= n for k in ("image", "info", "joints", "pose"))

    def now(self) -> float:
        """This node's ROS clock [s] (system time, as the realtime sim's)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def send(self, twist, stamp: float = 0.0):
        """Publish a command; realtime tests stamp it with `now` so that, delivered late (a
        retransmission on a loaded machine), it is stale on arrival rather than fresh."""
        from vsrl.ros import messages, topics

        self.pub.publish(messages.twist_msg(twist, topics.OPTICAL_FRAME, stamp))
        applied = np.asarray(twist, dtype=float)
        self.sent.append(applied if np.all(np.isfinite(applied)) else np.zeros(6))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def start_sim(*options: str):
    """`vsrl ros sim` on TASK in a subprocess on a domain of its own (loopback profile), with
    OVERRIDES and ``options``, and a Client on that domain: (process, client)."""
    domain_id = unique_domain_id()
    argv = [sys.executable, "-m", "vsrl.ros", "sim", str(TASK), "--seed", str(SEED),
            "--domain-id", str(domain_id), *options]
    for item in OVERRIDES:
        argv += ["--set", item]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=network.subprocess_environment(domain_id))
    client = Client(domain_id)
    client.sim = proc
    return proc, client


@contextlib.contextmanager
def running_sim(*options: str):
    """:func:`start_sim`'s (process, client); on leaving, the client closed and the process
    killed if it is still up."""
    proc, client = start_sim(*options)
    try:
        yield proc, client
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def stop_sim(proc) -> str:
    """Check that every socket of the running sim is on loopback, end it with SIGTERM and
    return its output (it must exit 0)."""
    assert violations(proc.pid) == []
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    return out


@pytest.fixture(scope="module")
def sim():
    with running_sim() as pair:
        yield pair


def test_lockstep_twists_reproduce_servo_env(sim):
    from vsrl.ros import messages

    proc, client = sim
    client.spin_until(client.counts_reach(1))  # the reset observation (latched)
    n0 = len(client.got["pose"])  # 1 unless another test of this file ran first here
    client.spin_until(client.linked())
    for k, twist in enumerate(TWISTS, start=1):
        client.send(twist)
        client.spin_until(client.counts_reach(n0 + k))
    # /clock is its own topic: the image of the last iteration says nothing of its arrival.
    last = messages.seconds(client.got["image"][-1].header.stamp)
    client.spin_until(lambda: any(messages.seconds(c.clock) == last for c in client.got["clock"]))
    n = n0 + len(TWISTS)
    assert {k: len(v) for k, v in client.got.items() if k != "clock"} == {
        "image": n, "info": n, "joints": n, "pose": n}  # N twists: N + 1 observations
    if n0 == 1:  # the whole episode, from its reset observation
        expected, joints, (intrinsics, lens) = _in_process_poses(OVERRIDES, SEED, client.sent)
        got = np.array([messages.transform_matrix(m) for m in client.got["pose"]])
        np.testing.assert_allclose(got, expected, atol=1e-9, rtol=0)
        np.testing.assert_allclose([m.position for m in client.got["joints"]], joints, atol=1e-12,
                                   rtol=0)
    else:
        expected, joints, (intrinsics, lens) = _in_process_poses(OVERRIDES, SEED, [])
    # stamps: sim time, one control period (1 s) per command; /clock agrees
    stamps = [messages.seconds(m.header.stamp) for m in client.got["image"]][-len(TWISTS):]
    assert np.diff(stamps).tolist() == [1.0] * (len(TWISTS) - 1)
    assert [messages.seconds(c.clock) for c in client.got["clock"]][-len(TWISTS):] == stamps
    image = messages.image_array(client.got["image"][-1], expect_size=(640, 480))
    assert image.shape == (480, 640, 3) and image.std() > 0  # rendered despite exact features
    assert client.got["image"][-1].header.frame_id == "wrist_camera_optical_frame"
    assert client.got["pose"][-1].child_frame_id == "wrist_camera_optical_frame"
    assert messages.camera_model(client.got["info"][-1]) == (intrinsics, lens)
    assert client.got["joints"][-1].name[0] == "shoulder_pan_joint"
    assert violations(proc.pid) == []
    import os

    assert violations(os.getpid()) == []


def test_refused_command_is_a_zero_twist_and_reset_returns_to_start(sim):
    from vsrl.ros import messages

    _, client = sim
    client.spin_until(client.counts_reach(1))
    n = len(client.got["pose"])
    client.spin_until(client.linked())
    client.send([float("nan"), 0, 0, 0, 0, 0])
    client.spin_until(client.counts_reach(n + 1))
    # refused: the iteration ran with a zero twist instead (the arm settles a little)
    expected, _, _ = _in_process_poses(OVERRIDES, SEED, client.sent)
    np.testing.assert_allclose(messages.transform_matrix(client.got["pose"][-1]), expected[-1],
                               atol=1e-9, rtol=0)
    assert client.reset_client.wait_for_service(timeout_sec=30)
    future = client.reset_client.call_async(client.Trigger.Request())
    client.spin_until(future.done)
    assert future.result().success
    client.sent.clear()  # a new episode
    client.spin_until(client.counts_reach(n + 2))
    start, _, _ = _in_process_poses(OVERRIDES, SEED, [])
    np.testing.assert_allclose(messages.transform_matrix(client.got["pose"][-1]), start[0],
                               atol=1e-9, rtol=0)


def test_sigterm_ends_the_sim_cleanly(sim):
    proc, client = sim
    client.spin_until(client.counts_reach(1))
    out = stop_sim(proc)
    assert "stopping on SIGTERM" in out and "Traceback" not in out, out


def test_realtime_holds_commands_and_halts_when_they_stop():
    """realtime: the latest command moves the camera each control period; once commands stop,
    the sim logs that it halts and the camera comes to rest. (No timing is asserted: the
    client sends until it sees motion, then waits until the camera rests.)"""
    from vsrl.ros import messages

    with running_sim("--mode", "realtime", "--set", "scene.control_dt=0.1",
                     "--command-timeout", "0.3", "--encoding", "mono8") as (proc, client):
        client.spin_until(client.counts_reach(1))
        start = messages.transform_matrix(client.got["pose"][0])

        def moved():
            client.send([0.0, 0.0, 0.05, 0.0, 0.0, 0.0], stamp=client.now())
            return np.abs(messages.transform_matrix(client.got["pose"][-1]) - start).max() > 1e-3

        client.spin_until(moved)

        def resting():
            poses = [messages.transform_matrix(m) for m in client.got["pose"][-3:]]
            return np.abs(poses[-1] - poses[0]).max() < 1e-6

        client.spin_until(resting)
        assert client.got["image"][-1].encoding == "mono8"
        out = stop_sim(proc)
        assert "halting the camera" in out, out


@pytest.mark.parametrize("key, value", [("controller.no_such_key", "1"), ("scene.width", "-3")])
def test_bad_config_exits_2_before_any_node(key, value, capsys):
    """A config error is reported like vsrl.run's (exit 2, the key named) before rclpy starts."""
    from vsrl.ros.sim_node import main

    assert main([str(TASK), "--set", f"{key}={value}"]) == 2
    assert key.split(".")[-1] in capsys.readouterr().err


def test_missing_task_exits_2(capsys):
    from vsrl.ros.sim_node import main

    assert main([str(ROOT / "tasks" / "no_such_task.toml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_robot_keeps_obeying_after_the_episode_ends():
    """Once ServoEnv's episode is over (here converged at once: a huge tolerance), commands
    still move the camera, through the scene's physics; the status says the episode ended."""
    from vsrl.ros.sim_node import SimRobot
    from vsrl.servo.config import load_text
    from vsrl.servo.env import ServoEnv

    cfg = load_text(TASK.read_text(), str(TASK), OVERRIDES + ["controller.tolerance_px=1e9"])
    env = ServoEnv(cfg, str(TASK))
    try:
        robot = SimRobot(env, seed=SEED)
        first = robot.reset()
        assert first.status == "converged" and first.time_s == 0.0
        after = [robot.step(np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.0])) for _ in range(2)]
        assert [s.status for s in after] == ["converged+", "converged+"]
        assert [s.time_s for s in after] == [1.0, 2.0] and [s.iteration for s in after] == [2, 3]
        # +z of the optical frame: the camera moved forward, towards the target
        forward = first.world_camera[:3, 2]
        assert (after[-1].world_camera[:3, 3] - first.world_camera[:3, 3]) @ forward > 0.02
        assert after[-1].image.shape == (480, 640, 3)
    finally:
        env.close()
