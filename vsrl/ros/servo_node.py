"""`python -m vsrl.ros servo TASK --out DIR`: any vsrl controller as a ROS 2 node (docs/ros.md,
"The servo node").

The task's controller (``controller.kind``: IBVS, PBVS, the hybrid, a learned policy, ...) is
built as ``vsrl.run`` builds it (:func:`vsrl.servo.build.build_episode`), on the task's own
:class:`~vsrl.servo.env.ServoEnv`, built in-process once: it renders the desired pose to give
s* (N, 2) [px] and Z* (N,) [m], the NN-RL grid and areas, and its feature pipeline
(``vsrl.vision.pipeline.FeaturePipeline``) measures every image that arrives
(:meth:`ServoEnv.observe_external`: blobs, tracker, noise, filter, depth, error norm, status),
exactly as the in-process loop measures its renders. The scene itself is never stepped here.

Subscribed (names are ROS parameters and options; defaults in vsrl/ros/topics.py):

    /wrist_camera/image_raw      sensor_msgs/Image (rgb8, bgr8, mono8)   one control iteration each
    /wrist_camera/camera_info    sensor_msgs/CameraInfo                  size checked against the task
    /vsrl/camera_pose            geometry_msgs/TransformStamped          world -> optical frame;
                                                                         simulation-only modes
    /joint_states                sensor_msgs/JointState                  trajectory.csv's q, qd

Published:

    /servo_node/delta_twist_cmds     geometry_msgs/TwistStamped   the optical-frame twist
                                                                  [m/s, rad/s], image's stamp
    /vsrl_servo/features             geometry_msgs/PolygonStamped measured s [px] (NaN: not seen)
    /vsrl_servo/desired_features     geometry_msgs/PolygonStamped s* [px]
    /vsrl_servo/error_norm           std_msgs/Float64             |s - s*| [px] (Eq 1), NaN unless
                                                                  every point is seen
    /vsrl_servo/status               std_msgs/String              "<status> <iteration>"

Depth and pose. A real camera gives pixels only: features.source = "pixels" with depth.mode =
"pnp" or "constant" needs nothing else. Two task settings need the camera's true pose, which
only a simulator knows (``vsrl ros sim`` publishes it on /vsrl/camera_pose): features.source =
"exact" (the projection of the target model at that pose) and depth.mode = "true". In them the
node waits, for each image, for the pose with the same stamp (a simulation-only mode, logged at
start); with ``--no-sim-pose`` it refuses them (exit 2). The tracker's identities are seeded at
the task's start pose, as ``vsrl.run`` seeds them.

Lockstep (the default; the sim's ``--mode lockstep``): one twist per image, so the pair
reproduces ``vsrl.run``'s trajectory on the same seed. Realtime: the same, with images at the
camera's rate.

Ends (exit codes of ``vsrl.run``: 0 converged, 3 not, 2 bad input, 1 error) with a zero twist
published, and writes config.toml, trajectory.csv, summary.json and figures/ into ``--out``:
on the task's own endings (converged, target_lost, max_iterations, no_command, ...); on
"stale_images" when no usable image has come for ``--stale-timeout`` s (the watchdog; also
before the first image, after ``--first-image-timeout`` s); on "robot_restarted" when an image's
stamp is older than the last one's (the robot's clock went back); on "interrupted" (Ctrl-C, SIGTERM).
A malformed image (encoding, size, data) or a camera_info that disagrees with the image is
answered by a zero twist and a log line, and does not count as an iteration.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from vsrl.ros import network, topics
from vsrl.run import BadInput, load_config

log = logging.getLogger("vsrl.ros.servo")

EXIT_CONVERGED, EXIT_UNEXPECTED, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED = 0, 1, 2, 3
MODES = ("lockstep", "realtime")
#: status when the watchdog stops the servo: no usable image for stale_timeout seconds.
STALE_IMAGES = "stale_images"
#: status when an image's stamp is older than the last one's: the robot's clock went back, i.e.
#: it restarted (a lockstep sim restarts at sim time 0; its reset service keeps the clock going).
ROBOT_RESTARTED = "robot_restarted"
INTERRUPTED = "interrupted"

FEATURES = "/vsrl_servo/features"
DESIRED_FEATURES = "/vsrl_servo/desired_features"
ERROR_NORM = "/vsrl_servo/error_norm"
STATUS = "/vsrl_servo/status"


def needs_pose(cfg) -> bool:
    """True when the task measures from the camera's true pose (simulation only): exact
    features, or depth.mode = "true"."""
    return cfg.features.source == "exact" or cfg.depth.mode == "true"


# -- the servo, without ROS --------------------------------------------------------------------
class RemoteServo:
    """One episode of a built controller on observations that arrive from outside.

    The loop of :func:`vsrl.servo.episode.run_episode`, turned inside out: each
    :meth:`on_observation` is one iteration k (observation k in, twist k out, one trajectory
    row), until :attr:`status` is set.
    """

    def __init__(self, ep, seed: int | None):
        from vsrl.telemetry import Trajectory

        self.ep, self.env, self.controller = ep, ep.env, ep.controller
        self.seed = seed
        self.traj = Trajectory(n_points=len(self.env.uv_desired), n_joints=self.env.n_joints)
        self.dt = float(self.env.config.scene.control_dt)
        self.idle_budget = self.env.config.controller.lost_target_iterations
        self.idle_for = 0
        #: None while the episode runs; then why it ended (ServoEnv's statuses, "no_command",
        #: "stale_images", "interrupted").
        self.status: str | None = None
        self.last = None  # the last ServoStep
        self.t0 = time.perf_counter()
        self.env.begin_external(seed)
        self.controller.reset()

    def on_observation(self, image: np.ndarray, oMc: np.ndarray | None,
                       joint_positions=None, joint_velocities=None) -> np.ndarray:
        """Measure one image (H, W, 3) uint8 (pose oMc (4, 4) in frame o or None; joints (J,)
        or None), compute, record; the twist (6,) [m/s, rad/s] to publish (zero once over)."""
        from vsrl.servo.episode import NO_COMMAND, NO_STATE
        from vsrl.sim import poses

        if self.status is not None:
            return np.zeros(6)
        nj = self.env.n_joints
        q = np.full(nj, np.nan) if joint_positions is None else np.asarray(joint_positions, float)
        qd = np.full(nj, np.nan) if joint_velocities is None else np.asarray(joint_velocities, float)
        obs = self.last = self.env.observe_external(image, oMc, q, qd)
        if not obs.actionable:  # past the budget: not computed on, not a row (as run_episode)
            self.status = obs.status
            return np.zeros(6)
        out = self.controller.compute(obs.features)
        twist = self.env.command(out.twist)
        k, info = obs.iteration, out.info
        if oMc is None:
            xyz, rpy = np.full(3, np.nan), np.full(3, np.nan)
        else:
            xyz, rpy = poses.xyz_rpy_from_pose(oMc)
        self.traj.append(iteration=k, t=(k - 1) * self.dt, camera_xyz_o=xyz, camera_rpy_deg_o=rpy,
                         twist=twist, q=obs.joint_positions, qd=obs.joint_velocities,
                         uv=obs.features.uv, visible=obs.features.visible,
                         error_norm=obs.error_norm, step=info.step, delta=info.delta,
                         state=np.asarray(info.state if info.state is not None else NO_STATE, float),
                         action=info.action, reward=float(info.reward), controller=info.controller)
        if obs.last:
            self.status = obs.status
            return np.zeros(6)
        self.idle_for = 0 if out.valid else self.idle_for + 1
        if self.idle_for >= self.idle_budget:
            self.status = NO_COMMAND
            return np.zeros(6)
        return np.asarray(twist, dtype=float)

    def stop(self, status: str) -> None:
        if self.status is None:
            self.status = status

    def write(self, out: Path, figures: bool, extra: dict) -> dict:
        """trajectory.csv, summary.json (the keys of vsrl.run's, plus ``extra``) and figures/."""
        from vsrl import telemetry
        from vsrl.servo import registry
        from vsrl.servo.task_run import start_record

        cfg, env, traj = self.env.config, self.env, self.traj
        status = self.status or INTERRUPTED
        traj.write_csv(out / "trajectory.csv")
        summary = telemetry.summarize(
            traj, task=cfg.task.name, controller=registry.label(cfg), seed=cfg.run.seed,
            status=status, converged=status == "converged", desired_xyz_o=cfg.desired.position,
            desired_rpy_deg_o=cfg.desired.rpy_deg, wall_time_s=time.perf_counter() - self.t0,
            extra={"recording": "off", "recording_complete": True, "plant": cfg.scene.plant,
                   "feature_source": cfg.features.source, **start_record(env),
                   "output_dir": str(out), **self.ep.notes, **extra})
        telemetry.write_summary_json(summary, out / "summary.json")
        if figures and len(traj) > 0:
            from vsrl.servo.task_run import write_figures

            write_figures(traj, out / "figures", cfg, env)
        return summary


# -- the node ----------------------------------------------------------------------------------
PARAMETERS = {  # name -> default (types follow the defaults)
    "image_topic": topics.IMAGE,
    "camera_info_topic": topics.CAMERA_INFO,
    "camera_pose_topic": topics.CAMERA_POSE,
    "joint_states_topic": topics.JOINT_STATES,
    "command_topic": topics.TWIST_COMMAND,
    "features_topic": FEATURES,
    "desired_features_topic": DESIRED_FEATURES,
    "error_norm_topic": ERROR_NORM,
    "status_topic": STATUS,
    "optical_frame": topics.OPTICAL_FRAME,
    "stale_timeout": 5.0,  # s without a usable image -> zero twist, stop
    "first_image_timeout": 60.0,  # s to wait for the first image
}


#: s an image waits for the joint states of its stamp (they come on another topic).
JOINTS_GRACE = 0.25
#: s the first image waits for the first joint states while a joint-state publisher is known
#: but none of its messages has come: DDS matches each topic on its own, so on a loaded machine
#: the image's endpoint can be matched seconds before the joint states' one.
FIRST_JOINTS_TIMEOUT = 10.0


def _key(stamp) -> tuple[int, int]:
    return (int(stamp.sec), int(stamp.nanosec))


class ServoNode:
    """The ROS side of a :class:`RemoteServo` (rclpy initialised through vsrl.ros.network)."""

    def __init__(self, servo: RemoteServo, use_pose: bool, overrides: dict | None = None,
                 node_name: str = "vsrl_servo"):
        import rclpy
        from geometry_msgs.msg import PolygonStamped, TransformStamped, TwistStamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from std_msgs.msg import Float64, String

        from vsrl.ros import messages

        self._rclpy, self._msgs, self._Float64, self._String = rclpy, messages, Float64, String
        self.servo, self.use_pose = servo, use_pose
        self.node = rclpy.create_node(node_name)
        values = dict(PARAMETERS, **(overrides or {}))
        for name, default in values.items():
            self.node.declare_parameter(name, default)
        p = self.params = {name: self.node.get_parameter(name).value for name in PARAMETERS}
        cfg = servo.env.config
        self.size = (cfg.scene.width, cfg.scene.height)
        # Transient local (latched) subscriptions: the sim's observation published before this
        # node started still arrives; a volatile driver's topics match them as well.
        latched = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        sub = self.node.create_subscription
        sub(Image, p["image_topic"], self._on_image, latched)
        sub(CameraInfo, p["camera_info_topic"], self._on_info, latched)
        sub(JointState, p["joint_states_topic"], self._on_joints, latched)
        if use_pose:
            sub(TransformStamped, p["camera_pose_topic"], self._on_pose, latched)
        pub = self.node.create_publisher
        self.pub_twist = pub(TwistStamped, p["command_topic"], reliable)
        self.pub_features = pub(PolygonStamped, p["features_topic"], reliable)
        self.pub_desired = pub(PolygonStamped, p["desired_features_topic"], latched)
        self.pub_error = pub(Float64, p["error_norm_topic"], reliable)
        self.pub_status = pub(String, p["status_topic"], latched)
        self.pub_desired.publish(messages.polygon_msg(servo.env.uv_desired, p["optical_frame"], 0.0))
        self._wMo = servo.env.task.wMo
        self._oMw = np.linalg.inv(self._wMo)
        self._images: dict = {}  # stamp -> Image waiting for its pose
        self._poses: dict = {}  # stamp -> wMc (4, 4)
        self._joints: dict = {}  # stamp -> (q, qd)
        self._joints_seen = False
        self._joints_warned = False
        self._info = None  # the latest CameraInfo
        self._info_warned = False
        self.started = time.monotonic()
        self.last_image = None  # monotonic time of the last usable image
        self.last_stamp = 0.0
        self._last_key = None  # stamp (sec, nanosec) of the last image servoed on
        self.rejected = 0
        self.timer = self.node.create_timer(0.1, self._watchdog)
        self.node.get_logger().info(
            f"vsrl servo up: {cfg.controller.kind} on {p['image_topic']}, twists on "
            f"{p['command_topic']}"
            + (f"; simulation-only: camera pose from {p['camera_pose_topic']} "
               f"(features.source={cfg.features.source!r}, depth.mode={cfg.depth.mode!r})"
               if use_pose else ""))

    @property
    def done(self) -> bool:
        return self.servo.status is not None

    # -- callbacks ---------------------------------------------------------------------------
    def _on_info(self, msg) -> None:
        self._info = msg

    def _on_joints(self, msg) -> None:
        self._joints[_key(msg.header.stamp)] = (np.array(msg.position), np.array(msg.velocity))
        self._trim(self._joints)
        self._joints_seen = True
        self._drain()

    def _on_pose(self, msg) -> None:
        self._poses[_key(msg.header.stamp)] = self._msgs.transform_matrix(msg)
        self._trim(self._poses)
        self._drain()

    def _on_image(self, msg) -> None:
        self._images[_key(msg.header.stamp)] = (msg, time.monotonic())
        self._trim(self._images)
        self._drain()

    @staticmethod
    def _trim(buffer: dict, keep: int = 8) -> None:
        for key in sorted(buffer)[:-keep]:
            del buffer[key]

    def _drain(self) -> None:
        """Process the waiting images, oldest first, whose pose is there (if one is needed).

        Topics arrive in no set order, so an image also waits for the joint states of its
        stamp (trajectory.csv's q, qd; NaN without them), as long as `_waits_for_joints` says."""
        if self._last_key is None and self.pub_twist.get_subscription_count() == 0:
            # No robot's command reader matched yet: the first twist would be dropped (the
            # topic is volatile), and a lockstep robot would wait for it forever.
            return
        for key in sorted(self._images):
            if self.done:
                return
            if self._last_key is not None and key < self._last_key:
                # Not servoed on: the twists so far were for the robot before its restart.
                self._images.clear()
                return self._halt(f"image stamp {key[0]}.{key[1]:09d} s is older than the last "
                                  f"one's {self._last_key[0]}.{self._last_key[1]:09d} s: the "
                                  "robot restarted", ROBOT_RESTARTED)
            if self.use_pose and key not in self._poses:
                return
            msg, arrived = self._images[key]
            if self._waits_for_joints(key, time.monotonic() - arrived):
                return
            del self._images[key]
            self._process(msg, key)

    def _waits_for_joints(self, key, age: float) -> bool:
        """Whether an image ``age`` s old still waits for the joint states of its stamp ``key``.

        Once any joint state came: up to JOINTS_GRACE. Before: not at all for a robot without
        joints; up to FIRST_JOINTS_TIMEOUT while the graph shows a publisher on the joint-states
        topic (its first message is on its way, as in lockstep, where the sim publishes them
        with every image); else up to JOINTS_GRACE (that publisher's discovery may trail the
        image's). An image that gives up is servoed with NaN joints, as without joint states."""
        if key in self._joints or self.servo.env.n_joints == 0:
            return False
        if self._joints_seen:
            return age < JOINTS_GRACE
        if age < JOINTS_GRACE:
            return True
        topic = self.params["joint_states_topic"]
        if age < FIRST_JOINTS_TIMEOUT and self.node.count_publishers(topic) > 0:
            return True
        if not self._joints_warned:
            self._joints_warned = True
            self.node.get_logger().warning(
                f"no joint states on {topic} for the first image in {age:.2g} s: "
                "trajectory.csv's q, qd are NaN until they come")
        return False

    def _reject(self, msg, why: str) -> None:
        self.rejected += 1
        self.node.get_logger().warning(f"image refused, zero twist: {why}")
        self._publish_twist(np.zeros(6), msg.header.stamp)

    def _process(self, msg, key) -> None:
        m, servo = self._msgs, self.servo
        info = self._info
        if info is not None and (int(info.width), int(info.height)) != (int(msg.width), int(msg.height)):
            return self._reject(msg, f"camera_info says {info.width} x {info.height}, the image is "
                                     f"{msg.width} x {msg.height}")
        if info is not None and not self._info_warned:
            self._check_intrinsics(info)
        try:
            image = m.image_array(msg, expect_size=self.size)
        except m.MessageError as err:
            return self._reject(msg, str(err))
        if image.ndim == 2:  # the pipeline's blob detector reads rgb
            image = np.repeat(image[..., None], 3, axis=2)
        oMc = None
        if self.use_pose:
            oMc = self._oMw @ self._poses.pop(key)
        joints = self._joints.pop(key, (None, None))
        if joints[0] is not None and len(joints[0]) != servo.env.n_joints:
            joints = (None, None)
        twist = servo.on_observation(image, oMc, *joints)
        self.last_image = time.monotonic()
        self.last_stamp = m.seconds(msg.header.stamp)
        self._last_key = key
        obs = servo.last
        self._publish_twist(twist, msg.header.stamp)
        frame, t = self.params["optical_frame"], m.seconds(msg.header.stamp)
        # For viewers (rviz2, rerun): built only while one listens, since a PolygonStamped of
        # Point32 objects costs about half a millisecond of Python per iteration.
        if self.pub_features.get_subscription_count():
            self.pub_features.publish(m.polygon_msg(obs.features.uv, frame, t))
        if self.pub_error.get_subscription_count():
            self.pub_error.publish(self._Float64(data=float(obs.error_norm)))
        self.pub_status.publish(self._String(data=f"{servo.status or 'running'} {obs.iteration}"))
        if servo.status is not None:
            self.node.get_logger().info(f"episode over: {servo.status} after {len(servo.traj)} "
                                        "iterations; zero twist published")

    def _check_intrinsics(self, info) -> None:
        """Warn once when the camera's K is not the task's (the controller uses the task's)."""
        self._info_warned = True
        K = self.servo.env.intrinsics
        k = list(info.k)
        ours = [K.fu, 0.0, K.u0, 0.0, K.fv, K.v0, 0.0, 0.0, 1.0]
        if not np.allclose(k, ours, rtol=1e-6, atol=1e-6):
            self.node.get_logger().warning(
                f"camera_info K {k} differs from the task's camera {ours}: the controller uses "
                "the task's (set [camera] fx, fy, cx, cy or calibration_file to match)")

    def _watchdog(self) -> None:
        if self.done:
            return
        self._drain()  # images that waited out JOINTS_GRACE
        now = time.monotonic()
        p = self.params
        if self.last_image is None:
            if now - self.started > p["first_image_timeout"]:
                listening = self.pub_twist.get_subscription_count() > 0
                self._halt(f"no usable image on {p['image_topic']} in {p['first_image_timeout']:g} s"
                           + ("" if listening else f" (nothing subscribes to {p['command_topic']})"))
        elif now - self.last_image > p["stale_timeout"]:
            self._halt(f"no usable image for {p['stale_timeout']:g} s (stale)")

    def _halt(self, why: str, status: str = STALE_IMAGES) -> None:
        self.node.get_logger().error(f"watchdog: {why}: zero twist, stopping")
        self.servo.stop(status)
        self.publish_zero()

    # -- publishing ------------------------------------------------------------------------
    def _publish_twist(self, twist: np.ndarray, stamp) -> None:
        self.pub_twist.publish(self._msgs.twist_msg(twist, self.params["optical_frame"],
                                                    self._msgs.seconds(stamp)))

    def publish_zero(self) -> None:
        """A zero twist now (stamped with the last image's stamp: sim time in lockstep)."""
        self.pub_twist.publish(self._msgs.twist_msg(np.zeros(6), self.params["optical_frame"],
                                                    self.last_stamp))


# -- command line ------------------------------------------------------------------------------
def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.ros servo",
                                description="A vsrl controller as a ROS 2 node (docs/ros.md).")
    p.add_argument("task", type=Path, help="task config (TOML), e.g. tasks/6_3_ibvs.toml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (repeatable), as vsrl.run")
    p.add_argument("--seed", type=int, help="run seed (overrides run.seed)")
    p.add_argument("--max-iterations", type=int, help="iteration budget (overrides the config)")
    p.add_argument("--out", type=Path, help="output folder (default logs/<task>/ros-<timestamp>)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--mode", choices=MODES, default="lockstep",
                   help="lockstep (one twist per image, with vsrl ros sim --mode lockstep) or "
                        "realtime (the same, at the camera's rate)")
    p.add_argument("--no-sim-pose", action="store_true",
                   help="refuse tasks that need the simulator's camera pose (exact features, "
                        "depth.mode = true): a real camera")
    p.add_argument("--stale-timeout", type=float, default=PARAMETERS["stale_timeout"],
                   help="s without a usable image before the watchdog stops (zero twist)")
    p.add_argument("--first-image-timeout", type=float, default=PARAMETERS["first_image_timeout"],
                   help="s to wait for the first image")
    for name in ("image_topic", "camera_info_topic", "camera_pose_topic", "joint_states_topic",
                 "command_topic", "features_topic", "desired_features_topic", "error_norm_topic",
                 "status_topic", "optical_frame"):
        p.add_argument("--" + name.replace("_", "-"), dest=name, default=PARAMETERS[name])
    network.add_options(p)
    p.set_defaults(rerun=None)  # vsrl.run's load_config reads it; the node records nothing
    return p.parse_args(argv)


def _load(args):
    """The task with --set, --seed and --max-iterations, as vsrl.run loads it (BadInput, exit 2,
    for a missing or invalid file), refused when --no-sim-pose meets a task that needs the pose."""
    cfg = load_config(args)
    if args.no_sim_pose and needs_pose(cfg):
        raise BadInput(
            f"{args.task}: features.source = {cfg.features.source!r}, depth.mode = "
            f"{cfg.depth.mode!r} need the camera's true pose, which a real camera does not give "
            "(--no-sim-pose): use features.source = \"pixels\" and depth.mode = \"pnp\" or "
            "\"constant\"")
    if cfg.run.rerun != "off":
        log.warning("run.rerun = %r is not recorded by the servo node (rerun off)", cfg.run.rerun)
    return cfg


def _out_dir(args, cfg) -> Path:
    import datetime as _dt

    from vsrl.run import REPO_ROOT

    out = args.out or (REPO_ROOT / "logs" / cfg.task.name
                       / _dt.datetime.now().strftime("ros-%Y%m%d-%H%M%S-%f"))
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".write_test").write_text("ok")
        (out / ".write_test").unlink()
    except OSError as err:
        raise BadInput(f"output folder {out} is not writable: {err}") from None
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    args = parse_args(argv[:len(argv) - len(ros_args)])
    logging.basicConfig(level=args.log_level.upper(), format="%(name)s: %(message)s")
    try:
        cfg = _load(args)
        out = _out_dir(args, cfg)
        return _run(cfg, args, out, ros_args)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception:  # noqa: BLE001 - last resort: report, exit 1 (a zero twist went out)
        traceback.print_exc()
        return EXIT_UNEXPECTED


def _run(cfg, args, out: Path, ros_args: list) -> int:
    import torch

    from vsrl.servo.build import build_episode
    from vsrl.servo.config import ConfigError
    from vsrl.servo.task_run import write_config
    from vsrl.sim.assets import AssetError
    from vsrl.sim.plants import PlantError

    torch.set_num_threads(1)
    write_config(cfg, out, str(args.task))
    try:
        ep = build_episode(cfg, str(args.task))
    except (ConfigError, AssetError, PlantError) as err:
        raise BadInput(str(err)) from None
    rclpy, stop = network.start_process("vsrl_servo", ros_args, network=args.network,
                                        domain_id=args.domain_id)
    servo = RemoteServo(ep, cfg.run.seed)
    node = executor = None
    try:
        node = ServoNode(servo, use_pose=needs_pose(cfg), overrides={
            "stale_timeout": args.stale_timeout, "first_image_timeout": args.first_image_timeout,
            **{name: getattr(args, name) for name in PARAMETERS if hasattr(args, name)}})
        executor = network.executor()
        executor.add_node(node.node)
        while not stop and not node.done and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
        if stop:
            node.node.get_logger().info(f"stopping on {signal.Signals(stop[0]).name}: zero twist")
            servo.stop(INTERRUPTED)
    finally:
        if node is not None:
            node.publish_zero()  # on every exit, error or not: the arm must not keep moving
            # Give DDS a moment to hand the last messages over before the participant goes.
            deadline = time.monotonic() + 0.3
            while executor is not None and time.monotonic() < deadline and rclpy.ok():
                executor.spin_once(timeout_sec=0.05)
            node.node.destroy_node()
        network.shutdown()
    try:
        summary = servo.write(out, figures=cfg.run.figures and not args.no_figures, extra={
            "transport": "ros2", "ros_mode": args.mode, "image_topic": args.image_topic,
            "command_topic": args.command_topic, "simulation_pose": needs_pose(cfg),
            "images_refused": node.rejected if node is not None else 0})
    finally:
        ep.close()
    print(f"{summary['status']} after {summary.get('iterations', len(servo.traj))} iterations; "
          f"outputs: {out}")
    return EXIT_CONVERGED if servo.status == "converged" else EXIT_NOT_CONVERGED


if __name__ == "__main__":
    sys.exit(main())
