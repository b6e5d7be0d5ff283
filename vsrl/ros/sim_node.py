"""`python -m vsrl.ros sim TASK`: a task's scene as a ROS 2 robot (docs/ros.md, "The sim node").

The physics is the task's :class:`~vsrl.servo.env.ServoEnv`: a command is a camera twist
[vx, vy, vz, wx, wy, wz] (m/s, rad/s) in the optical frame c, applied for one control period
(``scene.control_dt`` s) by ``ServoEnv.step``, so a run driven over ROS moves the camera exactly as
``vsrl.run`` would for the same twists and seed. The image is always rendered (exact features
need none, a ROS client does). Once the task's episode is over (converged, target lost, ...) the
robot keeps obeying: later commands step the scene's physics directly (``ServoEnv.dm_env``), as a
real arm ignores whether a servo has converged. The task's iteration budget is not applied.

Published (names are ROS parameters, defaults in vsrl/ros/topics.py), one set per observation:

    /clock                          rosgraph_msgs/Clock        sim time (lockstep only)
    /wrist_camera/image_raw         sensor_msgs/Image          rgb8 (or mono8), frame *_optical_frame
    /wrist_camera/camera_info       sensor_msgs/CameraInfo     K, D (plumb_bob) from [camera]
    /joint_states                   sensor_msgs/JointState     the arm's joints [rad, rad/s]
    /tf                             tf2_msgs/TFMessage         world -> wrist_camera_optical_frame
                                                               (only where tf2_msgs is installed)
    /vsrl/camera_pose               geometry_msgs/TransformStamped   the same transform
    /vsrl_sim/status                std_msgs/String            "<status> <iteration>"

Subscribed: ``/servo_node/delta_twist_cmds`` (geometry_msgs/TwistStamped, frame_id empty or the
optical frame). Service: ``/vsrl_sim/reset`` (std_srvs/Trigger).

Modes:
  lockstep (default): nothing moves between commands; each command is one control iteration,
      after which the sim clock advances by control_dt and one observation is published
      (stamped with the sim time, also on /clock). The reset observation is published at start.
  realtime: a wall-clock timer runs one iteration every control_dt seconds with the latest
      command; a command older than ``command_timeout`` s halts the camera (zero twist), as
      MoveIt Servo's incoming_command_timeout does. A command's age counts from its header
      stamp (the node's ROS clock), or from its arrival when the stamp is zero.

A command with a NaN / infinite entry, beyond ``max_linear_speed`` / ``max_angular_speed``, or in
another frame is refused with a log line and replaced by a zero twist (in lockstep the iteration
still runs, so a client waiting for the next image is answered).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsrl.ros import network, topics

log = logging.getLogger("vsrl.ros.sim")

EXIT_OK, EXIT_BAD_INPUT = 0, 2
MODES = ("lockstep", "realtime")


# -- the robot, without ROS ------------------------------------------------------------------
@dataclass(frozen=True)
class Snapshot:
    """One published observation.

    Attributes:
        time_s: sim time [s] (lockstep: control iterations since start x control_dt).
        image: (H, W, 3) uint8 rgb, as the camera (with its lens) sees it.
        world_camera: wMc (4, 4), the optical frame in the MuJoCo world [m].
        camera_pose: oMc (4, 4), the optical frame in the paper's world frame o [m].
        joint_names, joint_positions, joint_velocities: the arm's joints [rad, rad/s]; empty
            for the free camera.
        status: ServoEnv's status ("running", "converged", a plant fault, ...); after the
            episode's end "<end status>+" while the robot keeps moving.
        iteration: ServoEnv's iteration of the episode (1 at reset).
    """

    time_s: float
    image: np.ndarray
    world_camera: np.ndarray
    camera_pose: np.ndarray
    joint_names: tuple
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    status: str
    iteration: int


class SimRobot:
    """A ServoEnv driven one twist at a time, that keeps obeying after the episode's end."""

    def __init__(self, env, seed: int | None):
        self.env = env
        self.seed = seed
        env.task.render_images = True  # a ROS client needs the pixels, whatever the features
        env.max_iterations = sys.maxsize  # a robot does not stop after N commands
        self.control_dt = float(env.config.scene.control_dt)
        self.joint_names = tuple(env.physics.named.data.qpos.axes.row.names) if env.n_joints else ()
        self.ticks = 0  # control iterations since start: the sim clock
        self._step = None
        self._after = 0  # iterations past the episode's end

    def reset(self) -> Snapshot:
        self._step = self.env.reset(seed=self.seed)
        self._after = 0
        return self._snapshot(self._step.image, self._step.camera_pose, self._step.joint_positions,
                              self._step.joint_velocities, self._step.status, self._step.iteration)

    def step(self, twist: np.ndarray) -> Snapshot:
        """Apply ``twist`` (6,) for one control period; the observation after it."""
        self.ticks += 1
        if not self._step.last:
            s = self._step = self.env.step(twist)
            return self._snapshot(s.image, s.camera_pose, s.joint_positions, s.joint_velocities,
                                  s.status, s.iteration)
        self._after += 1
        raw = self.env.dm_env.step(np.asarray(twist, dtype=float)).observation
        return self._snapshot(self.env._through_lens(raw["image"]), raw["camera_pose"],
                              raw["joint_positions"], raw["joint_velocities"],
                              self._step.status + "+", self._step.iteration + self._after)

    def _snapshot(self, image, oMc, q, dq, status, iteration) -> Snapshot:
        return Snapshot(time_s=self.ticks * self.control_dt, image=image,
                        world_camera=self.env.task.wMo @ oMc, camera_pose=np.array(oMc),
                        joint_names=self.joint_names, joint_positions=np.array(q),
                        joint_velocities=np.array(dq), status=status, iteration=int(iteration))


def check_command(twist: np.ndarray, frame_id: str, max_linear: float, max_angular: float) -> str | None:
    """Why a command is refused (None: accepted). twist (6,) [m/s, rad/s]."""
    if frame_id not in ("", topics.OPTICAL_FRAME):
        return f"frame {frame_id!r} is not {topics.OPTICAL_FRAME!r} (the sim takes optical-frame twists)"
    if not np.all(np.isfinite(twist)):
        return f"non-finite twist {twist.tolist()}"
    linear, angular = float(np.linalg.norm(twist[:3])), float(np.linalg.norm(twist[3:]))
    if linear > max_linear:
        return f"linear speed {linear:.4g} m/s exceeds max_linear_speed {max_linear:g}"
    if angular > max_angular:
        return f"angular speed {angular:.4g} rad/s exceeds max_angular_speed {max_angular:g}"
    return None


# -- the node ----------------------------------------------------------------------------------
PARAMETERS = {  # name -> default (types follow the defaults)
    "image_topic": topics.IMAGE,
    "camera_info_topic": topics.CAMERA_INFO,
    "joint_states_topic": topics.JOINT_STATES,
    "command_topic": topics.TWIST_COMMAND,
    "camera_pose_topic": topics.CAMERA_POSE,
    "status_topic": topics.SIM_STATUS,
    "reset_service": topics.SIM_RESET,
    "world_frame": topics.WORLD_FRAME,
    "optical_frame": topics.OPTICAL_FRAME,
    "encoding": "rgb8",
    "mode": "lockstep",
    "command_timeout": 0.0,  # s; 0 = 1.5 control periods
    "max_linear_speed": 1.0,  # m/s
    "max_angular_speed": 3.0,  # rad/s
}


class SimNode:
    """The ROS side of a :class:`SimRobot` (rclpy already initialised through vsrl.ros.network)."""

    def __init__(self, robot: SimRobot, overrides: dict | None = None, node_name: str = "vsrl_sim"):
        # Imported here, not at the top: rclpy only after network.init ran (see main).
        import rclpy
        from geometry_msgs.msg import TransformStamped, TwistStamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from vsrl.ros import messages

        self._rclpy, self._msgs, self._JointState, self._Clock = rclpy, messages, JointState, Clock
        self._String = String
        self.robot = robot
        self.node = rclpy.create_node(node_name)
        values = dict(PARAMETERS, **(overrides or {}))
        for name, default in values.items():
            self.node.declare_parameter(name, default)
        p = {name: self.node.get_parameter(name).value for name in PARAMETERS}
        if p["mode"] not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {p['mode']!r}")
        if p["encoding"] not in ("rgb8", "mono8"):
            raise ValueError(f"encoding must be rgb8 or mono8, got {p['encoding']!r}")
        self.params = p
        self.mode = p["mode"]
        self.timeout = p["command_timeout"] or 1.5 * robot.control_dt
        # Reliable and latched (transient local, last sample): a client that starts after the
        # sim still gets the current observation; volatile subscribers (rviz2) match as well.
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        create = self.node.create_publisher
        self.pub_image = create(Image, p["image_topic"], latched)
        self.pub_info = create(CameraInfo, p["camera_info_topic"], latched)
        self.pub_joints = create(JointState, p["joint_states_topic"], latched) if robot.joint_names else None
        self.pub_pose = create(TransformStamped, p["camera_pose_topic"], latched)
        self.pub_status = create(String, p["status_topic"], latched)
        self.pub_clock = create(Clock, topics.CLOCK, 10) if self.mode == "lockstep" else None
        try:  # tf proper where the user's ROS has tf2_msgs (the pip extra does not)
            from tf2_msgs.msg import TFMessage

            self._TFMessage = TFMessage
            self.pub_tf = create(TFMessage, topics.TF, 10)
        except ImportError:
            self.pub_tf = None
        self.sub = self.node.create_subscription(TwistStamped, p["command_topic"], self._on_command, 10)
        self.srv = self.node.create_service(Trigger, p["reset_service"], self._on_reset)
        self._latest = None  # realtime: (twist (6,), wall time received)
        self._halted = False
        self.timer = (self.node.create_timer(robot.control_dt, self._on_tick)
                      if self.mode == "realtime" else None)
        self.published = 0
        # messages reused from one iteration to the next
        self._info = self._image = self._joints = None
        self.publish(robot.reset())
        self.node.get_logger().info(
            f"vsrl sim up ({self.mode}): images on {p['image_topic']}, twists on {p['command_topic']}")

    # -- callbacks ---------------------------------------------------------------------------
    def _accept(self, msg) -> np.ndarray:
        twist = self._msgs.twist_array(msg)
        why = check_command(twist, msg.header.frame_id, self.params["max_linear_speed"],
                            self.params["max_angular_speed"])
        if why is None:
            return twist
        self.node.get_logger().warning(f"command refused, zero twist instead: {why}")
        return np.zeros(6)

    def _now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _on_command(self, msg) -> None:
        twist = self._accept(msg)
        if self.mode == "lockstep":
            self.publish(self.robot.step(twist))
            return
        # A command's age counts from its stamp when it has one (MoveIt Servo's rule), else from
        # its arrival: on a loaded machine a command can reach this callback long after it was
        # sent (a DDS retransmission, a backlog in the reader's queue), and must not restart
        # an arm already halted for lack of fresh commands.
        stamp = self._msgs.seconds(msg.header.stamp)
        self._latest = (twist, stamp if stamp > 0.0 else self._now())

    def _on_tick(self) -> None:
        fresh = self._latest is not None and self._now() - self._latest[1] <= self.timeout
        if not fresh and not self._halted and self._latest is not None:
            self.node.get_logger().warning(
                f"no command for {self.timeout:g} s: halting the camera (zero twist)")
        self._halted = not fresh
        self.publish(self.robot.step(self._latest[0] if fresh else np.zeros(6)))

    def _on_reset(self, request, response):
        self._latest = None
        snap = self.robot.reset()
        self.publish(snap)
        response.success = True
        response.message = f"reset at sim time {snap.time_s:g} s, iteration {snap.iteration}"
        return response

    # -- publishing ------------------------------------------------------------------------
    def _seconds(self, snap: Snapshot) -> float:
        if self.mode == "lockstep":
            return snap.time_s
        return self.node.get_clock().now().nanoseconds * 1e-9

    def publish(self, snap: Snapshot) -> None:
        """One observation's messages: first what a servo waits for, by stamp, before it
        computes (the joint states, the camera pose, the image last of them), then the rest
        (camera_info, /tf, /clock, status), which this process publishes while the servo
        measures the image on the other core. A servo takes the latest camera_info, as
        image_transport's camera subscribers tolerate an image before its info."""
        m, p, t = self._msgs, self.params, self._seconds(snap)
        if self.pub_joints is not None:
            if self._joints is None:  # the names do not change
                self._joints = self._JointState(name=list(snap.joint_names))
            self._joints.header = m.header("", t)
            self._joints.position = snap.joint_positions.tolist()
            self._joints.velocity = snap.joint_velocities.tolist()
            self.pub_joints.publish(self._joints)
        pose = m.transform_msg(snap.world_camera, p["world_frame"], p["optical_frame"], t)
        self.pub_pose.publish(pose)
        self._image = m.image_msg(snap.image, p["optical_frame"], t, p["encoding"], reuse=self._image)
        self.pub_image.publish(self._image)
        if self._info is None:  # the camera does not change: only the stamp is new
            env = self.robot.env
            self._info = m.camera_info_msg(env.intrinsics, env.lens, p["optical_frame"], t)
        self._info.header = m.header(p["optical_frame"], t)
        self.pub_info.publish(self._info)
        # /tf and /clock are volatile (a late subscriber gets no old sample anyway): sent only
        # while something subscribes.
        if self.pub_tf is not None and self.pub_tf.get_subscription_count():
            self.pub_tf.publish(self._TFMessage(transforms=[pose]))
        if self.pub_clock is not None and self.pub_clock.get_subscription_count():
            self.pub_clock.publish(self._Clock(clock=m.stamp(t)))
        self.pub_status.publish(self._String(data=f"{snap.status} {snap.iteration}"))
        self.published += 1


# -- command line ------------------------------------------------------------------------------
def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.ros sim",
                                description="A task's scene as a ROS 2 robot (docs/ros.md).")
    p.add_argument("task", type=Path, help="task config (TOML), e.g. tasks/6_3_ibvs.toml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (repeatable), as vsrl.run")
    p.add_argument("--seed", type=int, help="run seed (overrides run.seed)")
    p.add_argument("--mode", choices=MODES, default="lockstep",
                   help="lockstep: one iteration per command (sim time on /clock); realtime: "
                        "one per control period of wall time, stale commands halt")
    p.add_argument("--encoding", choices=("rgb8", "mono8"), default="rgb8")
    p.add_argument("--command-timeout", type=float, default=0.0,
                   help="realtime: seconds after which a command is stale (0 = 1.5 periods)")
    p.add_argument("--image-topic", default=topics.IMAGE)
    p.add_argument("--camera-info-topic", default=topics.CAMERA_INFO)
    p.add_argument("--command-topic", default=topics.TWIST_COMMAND)
    network.add_options(p)
    return p.parse_args(argv)


def _load(args):
    from vsrl.servo.config import load_text

    if not args.task.is_file():
        raise FileNotFoundError(f"{args.task}: task config not found")
    overrides = list(args.overrides) + ([f"run.seed={args.seed}"] if args.seed is not None else [])
    return load_text(args.task.read_text(), str(args.task), overrides)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # rclpy's own arguments (--ros-args -p name:=value ...) go to rclpy.init untouched.
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    args = parse_args(argv[:len(argv) - len(ros_args)])
    logging.basicConfig(level=args.log_level.upper(), format="%(name)s: %(message)s")
    from vsrl.servo.config import ConfigError

    try:
        cfg = _load(args)
    except (ConfigError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from vsrl.servo.env import ServoEnv

    # The sim's own view of the episode (its status topic, the zero twist with nothing in view)
    # is the ground truth, the exact projection: a robot has no blob detector, and measuring
    # the image here as well as in the servo would cost a second feature pipeline per iteration.
    # The image it publishes is rendered either way.
    truth = cfg.model_copy(update={"features": dataclasses.replace(cfg.features, source="exact")})
    env = ServoEnv(truth, str(args.task))
    rclpy, stop = network.start_process("vsrl_sim", ros_args, network=args.network,
                                        domain_id=args.domain_id)

    sim = executor = None
    try:
        sim = SimNode(SimRobot(env, cfg.run.seed), overrides={
            "mode": args.mode, "encoding": args.encoding, "command_timeout": args.command_timeout,
            "image_topic": args.image_topic, "camera_info_topic": args.camera_info_topic,
            "command_topic": args.command_topic})
        executor = network.executor()
        executor.add_node(sim.node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        sim.node.get_logger().info(
            f"stopping on {signal.Signals(stop[0]).name if stop else 'shutdown'} after "
            f"{sim.robot.ticks} iterations")
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if executor is not None:
            executor.shutdown()
        if sim is not None:
            sim.node.destroy_node()
        network.shutdown()
        env.close()
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
