"""The physics layer of the servo task, as a dm_control task: action = camera twist,
observation = wrist image + arm state + camera pose + plant status.

Style of dm_control's suite: the Physics subclass only reads state out; the Task resets the
episode, applies the action through the plant (the arm's DLS mapping or the free camera) and
builds observations. Features, the goal, the reward (Eq 18) and the servo's termination are
``vsrl.servo.env.ServoEnv``'s, which wraps this environment; its reward here is therefore 0, and its
only termination is a physics error. Controllers never see this module.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper as dm_wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from vsrl.util import checks as _checks
from vsrl.util.clock import PAPER_CONTROL_DT
from vsrl.vision import tag as _tag
from vsrl.sim import arms, assets, poses
from vsrl.sim.plants import make_plant, site_pose
from vsrl.sim.rendering import WristCamera
from vsrl.sim.status import Status
from vsrl.sim.twist_mapping import ENVELOPES, TwistMappingConfig

PAPER_WORLD_SITE = "paper_world"


@dataclass(frozen=True)
class SceneSettings:
    """The scene a task file declares (its ``[scene]`` table; each field is the key of the same
    name, declared and checked here once)."""

    plant: str = "arm"  # "arm" (an arm in physics) or "free" (the paper's free-flying camera)
    target: str = "points"  # "points" (Section 6), "blobs" (Section 7) or "apriltag" (docs/tag.md)
    robot: str = arms.DEFAULT_ARM  # the arm of plant "arm" (vsrl.sim.arms: "ur5", "panda")
    width: int = 640
    height: int = 480
    greyscale: bool = False
    fovy_deg: float = 45.0  # vertical field of view, in (0, 180): sets the focal length
    # A custom MJCF scene instead of the built-in one of (plant, target, robot). It must name
    # its parts as the built-in scenes do (wrist_camera, optical_frame, paper_world, point_i);
    # the arm's kinematics are read from this same file.
    model_file: str = ""
    # One control iteration [s], in (0, 10]: the paper's clock (vsrl.util.clock) by default;
    # 0.04 s (the camera's 25 fps) is the real-time variant.
    control_dt: float = PAPER_CONTROL_DT
    # MuJoCo steps per control iteration: the physics time step is control_dt / physics_substeps
    # (1 s / 20 = 0.05 s, 0.04 s / 20 = 2 ms), so a long control period costs no more physics.
    physics_substeps: int = 20
    # The arm's camera twist is re-mapped to joint velocities every this many sub-steps, as a
    # Cartesian velocity interface holds the twist (not the joint speeds) over the period.
    remap_substeps: int = 4
    # The arm's safe envelope (vsrl.sim.twist_mapping): "halt" stops the arm (and the episode)
    # at the hard singularity threshold and at a joint commanded into its limit margin;
    # "scale" slows the motion toward a singularity or a joint limit instead (MoveIt Servo's
    # rule) and never halts. The free camera has neither.
    twist_envelope: str = "halt"
    # The tag printed on the "apriltag" target (vsrl.vision.tag: an AprilTag family or an
    # ArUco dictionary, and the tag's id in it); the other targets ignore both.
    tag_family: str = "tag36h11"
    tag_id: int = 0

    def __post_init__(self):
        # A SettingError names the field: the task config reports it as scene.<name>.
        _checks.choice("plant", self.plant, ("arm", "free"))
        _checks.choice("target", self.target, ("points", "blobs", "apriltag"))
        _checks.choice("robot", self.robot, tuple(arms.known_arms()))
        _checks.integer("width", self.width, 16)
        _checks.integer("height", self.height, 16)
        _checks.boolean("greyscale", self.greyscale)
        _checks.in_range("fovy_deg", self.fovy_deg, 0.0, 180.0, high_open=True)
        _checks.in_range("control_dt", self.control_dt, 0.0, 10.0)
        _checks.integer("physics_substeps", self.physics_substeps, 1)
        if self.physics_substeps > 10000:
            raise _checks.SettingError("physics_substeps", self.physics_substeps, "must be <= 10000")
        _checks.integer("remap_substeps", self.remap_substeps, 1)
        _checks.choice("twist_envelope", self.twist_envelope, ENVELOPES)
        _tag.check_tag(self.tag_family, self.tag_id)

    @property
    def tag(self) -> tuple[str, int] | None:
        """(family, id) of the printed tag of the "apriltag" target; None for the others."""
        return (self.tag_family, self.tag_id) if self.target == "apriltag" else None


@dataclass(frozen=True)
class SceneConfig(SceneSettings):
    """What the task needs to build and start an episode: the task file's scene and what the
    environment adds to it (the start pose, the camera's intrinsics, an occluder)."""

    # (fx, fy, cx, cy) [px, pixel-centre convention] of the wrist camera instead of fovy_deg.
    intrinsics_px: tuple[float, float, float, float] | None = None
    occluder: str | None = None  # shape of an occluder to add (vsrl.sim.occluder), or none
    start_xyz_o: tuple[float, float, float] = (0.688, -0.7, -0.5)  # Table 1 initial position
    start_rpy_deg: tuple[float, float, float] = (5.0, -5.0, 5.0)
    time_limit: float = math.inf
    mapping: TwistMappingConfig = field(default_factory=TwistMappingConfig)

    def __post_init__(self):
        super().__post_init__()
        if self.mapping.envelope != self.twist_envelope:
            # One source of truth: the scene's key sets the mapping's mode.
            object.__setattr__(self, "mapping",
                               dataclasses.replace(self.mapping, envelope=self.twist_envelope))
        for name in ("start_xyz_o", "start_rpy_deg"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(float(x)) for x in v):
                raise _checks.SettingError(name, v, "must be three finite numbers")


def scene_file(config: SceneConfig):
    """The MJCF the episode compiles: `model_file`, else the built-in scene of (plant, target,
    robot). The arm plant's kinematics are built from this same file."""
    return config.model_file or assets.scene_path(config.plant, config.target, config.robot)


class ServoPhysics(dm_mujoco.Physics):
    """Physics that records a MuJoCo warning instead of raising, so the task can end the
    episode with status physics_error rather than crash the run."""

    physics_error: str | None = None
    #: Called before every `hook_every`-th MuJoCo sub-step after the first (the task re-maps
    #: the held camera twist there).
    substep_hook = None
    hook_every: int = 1

    @property
    def kinematic(self) -> bool:
        """No joints and no actuator state (the free camera: a mocap body): every pose follows
        from the mocap state alone, and a MuJoCo step integrates nothing but the clock."""
        model = self.model
        return model.nq == 0 and model.na == 0

    def update_poses(self) -> None:
        """Recompute what depends on positions after they changed: ``forward()``, or for a
        kinematic scene only its position stages (kinematics, centres of mass, cameras and
        lights), which are all a kinematic scene's observation and render read, bit for bit
        as ``forward()`` computes them, at a sixth of its cost (issue 14)."""
        if self.kinematic:
            m, d = self.model.ptr, self.data.ptr
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_camlight(m, d)
        else:
            self.forward()

    def step(self, nstep: int = 1) -> None:
        try:
            if self.substep_hook is None:
                model = self.model
                if self.kinematic:
                    # A kinematic scene (the free camera: a mocap body, no joints, no
                    # actuator state): MuJoCo's sub-steps integrate nothing but the clock,
                    # and after_step's update_poses() computes every pose from the mocap state.
                    # Advance the clock as mj_step does (one addition per step, the same
                    # floating-point sums) and skip the rest.
                    data, h = self.data, model.opt.timestep
                    t = data.time
                    for _ in range(nstep):
                        t += h
                    data.time = t
                    return
                super().step(nstep)
                return
            # Chunks of `hook_every` sub-steps in one mj_step call each; the task's before_step
            # has just mapped the twist for the first chunk.
            for start in range(0, nstep, self.hook_every):
                if start:
                    self.substep_hook(self)
                super().step(min(self.hook_every, nstep - start))
        except control.PhysicsError as err:
            self.physics_error = str(err)

    def paper_world_pose(self) -> np.ndarray:
        """wMo: the paper's world frame o in the MuJoCo world."""
        return site_pose(self, PAPER_WORLD_SITE)

    def target_points_w(self) -> np.ndarray:
        """(N, 3) world positions of the target's feature points (sites point_0..)."""
        names = [self.model.site(i).name for i in range(self.model.nsite)]
        idx = sorted((int(n.split("_")[1]), n) for n in names if n.startswith("point_"))
        return np.array([self.named.data.site_xpos[n] for _, n in idx])


class VisualServoTask(base.Task):
    """Servo the wrist camera; the action is the camera twist in the optical frame."""

    def __init__(self, config: SceneConfig, random=None):
        super().__init__(random=random)
        self.config = config
        self.plant = make_plant(config.plant, config.mapping, scene_file=scene_file(config),
                                robot=config.robot)
        self.camera: WristCamera | None = None
        self.status = Status.OK
        self.wMo = np.eye(4)
        #: Render the wrist camera every step. False puts a black image of the same shape in the
        #: observation: for runs whose features come from the exact projection and that record
        #: no images (e.g. sweeps), the render is most of a step's cost.
        self.render_images = True
        self._blank: np.ndarray | None = None
        self._oMw: np.ndarray | None = None
        self._oMw_of: np.ndarray | None = None

    # -- episode -------------------------------------------------------------------------
    def start_pose_w(self) -> np.ndarray:
        return self.wMo @ poses.pose_from_xyz_rpy(self.config.start_xyz_o, self.config.start_rpy_deg)

    def set_start_pose(self, xyz_o, rpy_deg) -> None:
        """Start the next episode elsewhere (e.g. to render the desired image first)."""
        self.config = dataclasses.replace(self.config, start_xyz_o=tuple(map(float, xyz_o)),
                                          start_rpy_deg=tuple(map(float, rpy_deg)))

    def initialize_episode(self, physics: ServoPhysics) -> None:
        physics.physics_error = None
        # A plant that re-maps nothing between sub-steps (the free camera) gets them all in
        # one MuJoCo call: the same steps, without a Python round trip every few of them.
        physics.substep_hook = self._track_twist if getattr(self.plant, "tracks", True) else None
        physics.hook_every = self.config.remap_substeps
        self.wMo = physics.paper_world_pose()
        self._oMw, self._oMw_of = poses.inverse(self.wMo), self.wMo  # for camera_pose_o
        self.plant.reset(physics, self.start_pose_w())
        if self.camera is None:
            self.camera = WristCamera(physics, self.config.width, self.config.height,
                                      self.config.greyscale)
        self.status = Status.OK

    def before_step(self, action, physics: ServoPhysics) -> None:
        self.status = self.plant.apply_twist(physics, np.asarray(action, dtype=float),
                                             self.config.control_dt)

    def _track_twist(self, physics: ServoPhysics) -> None:
        status = self.plant.track(physics)
        if status != Status.OK and self.status == Status.OK:
            self.status = status

    def after_step(self, physics: ServoPhysics) -> None:
        # mj_step leaves positions-dependent quantities (site poses) at the state before its
        # last integration; recompute them so the observation is the camera where it is now.
        physics.update_poses()
        if physics.physics_error is not None:
            self.status = Status.PHYSICS_ERROR

    # -- specs and observations -------------------------------------------------------------
    def action_spec(self, physics):
        return specs.Array(shape=(6,), dtype=np.float64, name="camera_twist")

    def observation_spec(self, physics):
        n = physics.model.nq
        shape = ((self.config.height, self.config.width) if self.config.greyscale
                 else (self.config.height, self.config.width, 3))
        return collections.OrderedDict(
            image=specs.Array(shape, np.uint8, "image"),
            joint_positions=specs.Array((n,), np.float64, "joint_positions"),
            joint_velocities=specs.Array((n,), np.float64, "joint_velocities"),
            camera_pose=specs.Array((4, 4), np.float64, "camera_pose"),
            status=specs.Array((), np.int32, "status"),
        )

    def camera_pose_o(self, physics) -> np.ndarray:
        """oMc: the optical frame in the paper's world frame."""
        oMw = self._oMw
        if oMw is None or self._oMw_of is not self.wMo:  # wMo replaced from outside
            oMw = self._oMw = poses.inverse(self.wMo)
            self._oMw_of = self.wMo
        return oMw @ self.plant.camera_pose(physics)

    def get_observation(self, physics):
        return collections.OrderedDict(
            image=self.camera.render() if self.render_images else self._blank_image(),
            joint_positions=self.plant.joint_positions(physics),
            joint_velocities=self.plant.joint_velocities(physics),
            camera_pose=self.camera_pose_o(physics),
            status=np.int32(self.status),
        )

    def _blank_image(self) -> np.ndarray:
        if self._blank is None:
            shape = ((self.config.height, self.config.width) if self.config.greyscale
                     else (self.config.height, self.config.width, 3))
            self._blank = np.zeros(shape, np.uint8)
            self._blank.setflags(write=False)
        return self._blank

    def get_reward(self, physics) -> float:
        # Rewards need the measured features: ServoEnv computes Eq 18 from them.
        return 0.0

    def get_termination(self, physics):
        if self.status == Status.PHYSICS_ERROR:
            return 0.0
        return None


def make_environment(config: SceneConfig, seed: int | None = None) -> control.Environment:
    """A dm_control Environment for the scene; its step takes a camera twist."""
    model = assets.compile_scene(config.plant, config.target, width=config.width,
                                 height=config.height, fovy_deg=config.fovy_deg,
                                 intrinsics_px=config.intrinsics_px, occluder=config.occluder,
                                 path=scene_file(config), tag=config.tag)
    # The time step follows the control period, so an iteration costs the same number of MuJoCo
    # steps on any clock. The velocity servos are integrated implicitly (implicitfast), which
    # keeps them stable and tracking at 50 ms steps (tests/test_sim_task.py).
    model.opt.timestep = config.control_dt / config.physics_substeps
    physics = ServoPhysics.from_model(dm_wrapper.MjModel(model))
    n_sub = config.physics_substeps
    task = VisualServoTask(config, random=np.random.RandomState(seed))
    return control.Environment(physics, task, time_limit=config.time_limit,
                               n_sub_steps=n_sub, legacy_step=False)
