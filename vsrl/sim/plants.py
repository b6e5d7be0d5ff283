"""The two plants behind one twist interface: an arm (physics, Pinocchio DLS mapping; the UR5
or the Panda of `vsrl.sim.arms`, kinematics from the episode's own scene) and the paper's
free-flying camera (kinematic, exponential-map integration).

Both take a camera twist [vx vy vz wx wy wz] in the optical frame (m/s, rad/s) and report a
`Status`. Poses: `wMc` is the optical frame in the MuJoCo world.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from vsrl.sim import arms
from vsrl.sim.kinematics import ArmKinematics
from vsrl.sim.status import Status
from vsrl.sim.twist_mapping import JointCommand, TwistMappingConfig, map_twist

OPTICAL_SITE = "optical_frame"


class PlantError(RuntimeError):
    """The plant cannot reach a requested start pose."""


def site_pose(physics, name: str) -> np.ndarray:
    """4x4 world pose of a MuJoCo site."""
    return site_pose_by_id(physics, physics.model.site(name).id)


def site_pose_by_id(physics, site_id: int) -> np.ndarray:
    """4x4 world pose of the MuJoCo site with index ``site_id`` (for the per-iteration path:
    the id looked up once, no named indexing)."""
    data = physics.data
    M = np.eye(4)
    M[:3, :3] = data.site_xmat[site_id].reshape(3, 3)
    M[:3, 3] = data.site_xpos[site_id]
    return M


class _OpticalSite:
    """The optical-frame site's index, looked up once per model."""

    _model = None
    _id = -1

    def pose(self, physics) -> np.ndarray:
        model = physics.model
        if model is not self._model:
            self._id = model.site(OPTICAL_SITE).id
            self._model = model
        return site_pose_by_id(physics, self._id)


class ArmPlant:
    """An arm with velocity-servoed joints; the twist is mapped to joint velocities each step.

    `kinematics`: the Pinocchio model of the scene's own arm (default: the built-in scene of
    `arm`); `arm`: the robot's entry in `vsrl.sim.arms` (home keyframe, joint speed limit).
    """

    kind = "arm"

    def __init__(self, mapping: TwistMappingConfig | None = None,
                 kinematics: ArmKinematics | None = None, arm: arms.ArmSpec | None = None):
        self.arm = arm or arms.get_arm(arms.DEFAULT_ARM)
        self.kinematics = kinematics or ArmKinematics.from_scene(self.arm.scene_path("points"))
        mapping = mapping or TwistMappingConfig()
        if self.arm.max_joint_speed < mapping.max_joint_speed:
            # The arm's own speed limit wins (the Panda's 2.175 rad/s); the UR5's equals the
            # default pi, so its mapping is left exactly as configured.
            mapping = dataclasses.replace(mapping, max_joint_speed=self.arm.max_joint_speed)
        self.mapping = mapping
        self.last_command = JointCommand(np.zeros(self.kinematics.nq), Status.OK, 1.0, float("nan"))
        self._held_twist: np.ndarray | None = None
        self._q_rest: np.ndarray | None = None  # null-space rest posture of a redundant arm
        self._site = _OpticalSite()

    def home_qpos(self, physics) -> np.ndarray:
        return np.asarray(physics.model.key_qpos[physics.model.key(self.arm.home_key).id]).copy()

    def reset(self, physics, wMc: np.ndarray) -> None:
        # The episode's model must be the one the kinematics were built from.
        self.kinematics.check_matches(physics.model)
        self._q_rest = self.home_qpos(physics)
        ik = self.kinematics.inverse(wMc, self._q_rest)
        if not ik.converged:
            raise PlantError(
                f"the arm cannot reach the start pose (IK error {ik.position_error_m:.2e} m, "
                f"{np.rad2deg(ik.orientation_error_rad):.2e} deg)")
        physics.data.qpos[:] = ik.q
        physics.data.qvel[:] = 0.0
        physics.data.ctrl[:] = 0.0
        self._held_twist = None
        physics.forward()

    #: The task re-maps the held twist between sub-steps (``track``).
    tracks = True

    def apply_twist(self, physics, twist: np.ndarray, dt: float) -> Status:
        twist = np.array(twist, dtype=float)  # held: a copy the caller cannot change
        status = self._map(physics, twist)
        self._held_twist = twist if status == Status.OK else None
        return status

    def _map(self, physics, twist: np.ndarray) -> Status:
        q = physics.data.qpos.copy()
        J = self.kinematics.jacobian(q)
        cmd = map_twist(twist, J, q, self.kinematics.lower, self.kinematics.upper, self.mapping,
                        q_rest=self._q_rest, jacobian_at=self.kinematics.jacobian)
        physics.data.ctrl[:] = cmd.qdot
        self.last_command = cmd
        return cmd.status

    def track(self, physics) -> Status:
        """Re-map the twist of the current iteration at the current joint angles (the task calls
        this every `remap_substeps` sub-steps): a Cartesian velocity interface holds the camera twist, not the joint
        velocities, constant over the control period (on the 1 s clock, joint velocities held
        for a whole iteration bend a 4 cm camera step by ~5 %)."""
        if self._held_twist is None:
            return Status.OK
        status = self._map(physics, self._held_twist)
        if status != Status.OK:
            self._held_twist = None
        return status

    def camera_pose(self, physics) -> np.ndarray:
        return self._site.pose(physics)

    def joint_positions(self, physics) -> np.ndarray:
        return np.asarray(physics.data.qpos).copy()

    def joint_velocities(self, physics) -> np.ndarray:
        return np.asarray(physics.data.qvel).copy()

    def link_positions(self, physics) -> np.ndarray:
        return self.kinematics.joint_origins(physics.data.qpos)


#: The free camera's joint positions and velocities: none (read-only, so one array serves).
_NO_JOINTS = np.zeros(0)
_NO_JOINTS.setflags(write=False)

#: The free camera's command after every valid twist (immutable: shared).
_FREE_OK = JointCommand(_NO_JOINTS, Status.OK, 1.0, 1.0)


class FreeCameraPlant:
    """A camera body moved kinematically: wMc <- wMc exp(dt [v; w]), the twist held over the
    control period (the paper's Matlab simulation, ViSP's simulator camera).

    The pose is a Pinocchio ``SE3`` composed with ``pin.exp6`` in C++ (a 4 x 4 product in
    numpy and an SVD cost about 20x as much per iteration, issue 14). Its rotation is taken
    back from the unit quaternion MuJoCo is given for the mocap body every iteration, so
    thousands of products do not drift off SO(3), and the pose kept here is the one MuJoCo
    renders.
    """

    kind = "free"
    #: The whole iteration's motion is applied at once: nothing to do between sub-steps, so
    #: the task runs them in one MuJoCo call.
    tracks = False

    def __init__(self):
        self._wMc = pin.SE3.Identity()
        self._quat = np.empty(4)
        self._rot = np.empty(9)
        self.last_command = _FREE_OK
        self._site = _OpticalSite()

    def reset(self, physics, wMc: np.ndarray) -> None:
        wMc = np.asarray(wMc, dtype=float)
        self._wMc = pin.SE3(wMc[:3, :3].copy(), wMc[:3, 3].copy())
        self._write(physics)
        physics.forward()

    def apply_twist(self, physics, twist: np.ndarray, dt: float) -> Status:
        twist = np.asarray(twist, dtype=float)
        if twist.shape != (6,) or not all(map(math.isfinite, twist.tolist())):
            self.last_command = JointCommand(_NO_JOINTS, Status.INVALID_COMMAND, 0.0, 1.0)
            return Status.INVALID_COMMAND
        self._wMc = self._wMc * pin.exp6(twist * dt)
        self._write(physics)
        self.last_command = _FREE_OK
        return Status.OK

    def track(self, physics) -> Status:
        """Nothing to do between sub-steps: the whole iteration's motion is applied at once."""
        return Status.OK

    def _write(self, physics) -> None:
        """Give MuJoCo the pose as mocap position and unit quaternion, and keep the rotation
        of that quaternion (the nearest rotation to the product, to rounding)."""
        quat, rot, M = self._quat, self._rot, self._wMc
        mujoco.mju_mat2Quat(quat, M.rotation.reshape(-1))
        mujoco.mju_normalize4(quat)
        mujoco.mju_quat2Mat(rot, quat)
        M.rotation = rot.reshape(3, 3)
        physics.data.mocap_pos[0] = M.translation
        physics.data.mocap_quat[0] = quat

    def camera_pose(self, physics) -> np.ndarray:
        return self._site.pose(physics)

    def joint_positions(self, physics) -> np.ndarray:
        return _NO_JOINTS

    def joint_velocities(self, physics) -> np.ndarray:
        return _NO_JOINTS

    def link_positions(self, physics) -> np.ndarray:
        return self.camera_pose(physics)[:3, 3][None, :]


def make_plant(kind: str, mapping: TwistMappingConfig | None = None, *,
               scene_file: str | Path | None = None, robot: str = arms.DEFAULT_ARM):
    """The plant of a scene. For the arm, `scene_file` is the MJCF the episode compiles (its
    kinematics are built from it; default: the robot's built-in points scene) and `robot` names
    the arm in `vsrl.sim.arms` (home keyframe, speed limit). Both are ignored by "free"."""
    if kind == "arm":
        arm = arms.get_arm(robot)
        scene = Path(scene_file) if scene_file else arm.scene_path("points")
        return ArmPlant(mapping, ArmKinematics.from_scene(scene), arm)
    if kind == "free":
        return FreeCameraPlant()
    raise ValueError(f"unknown plant {kind!r} (expected 'arm' or 'free')")
