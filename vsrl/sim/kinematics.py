"""Arm kinematics with Pinocchio: forward kinematics, Jacobian and inverse kinematics of the
camera optical frame.

Pinocchio reads the MJCF that MuJoCo compiles for the episode: the scene file (built-in or a
custom `scene.model_file`) flattened into one file with absolute mesh paths, so the kinematics
are always those of the scene's own arm. It keeps MJCF sites as frames, so the `optical_frame`
site is a Pinocchio frame, in the MuJoCo world frame. The constructor checks that Pinocchio's
joints are MuJoCo's qpos, in the same order.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from vsrl.sim import arms, assets

OPTICAL_FRAME = "optical_frame"


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray
    converged: bool
    iterations: int
    position_error_m: float
    orientation_error_rad: float


class ArmKinematics:
    """Kinematic model of an arm up to the optical frame c, in the MuJoCo world frame w.

    `model_file`: an MJCF scene or arm file (includes and example-robot-data meshes resolved as
    MuJoCo loads them); default: the UR5 of models/ur5_arm.xml. Use `from_scene` for the
    episode's scene.
    """

    def __init__(self, model_file: str | Path | None = None, frame: str = OPTICAL_FRAME):
        path = Path(model_file) if model_file else arms.get_arm(arms.DEFAULT_ARM).arm_path
        spec = assets.load_spec(path)
        try:
            mj_model = spec.compile()  # what MuJoCo simulates
            xml = spec.to_xml()
        except ValueError as err:
            raise assets.AssetError(f"cannot compile {path}: {err}") from err
        with tempfile.TemporaryDirectory() as tmp:
            flat = Path(tmp) / (path.stem + "_flat.xml")
            flat.write_text(xml)
            try:
                self.model = pin.buildModelFromMJCF(str(flat))
            except (ValueError, RuntimeError) as err:
                raise assets.AssetError(
                    f"{path}: Pinocchio cannot read the scene ({err}); a scene for the arm plant "
                    "may hold no joints but the arm's, between the world and its optical "
                    "frame") from err
        self.data = self.model.createData()
        self.source = path
        if not self.model.existFrame(frame):
            raise assets.AssetError(f"frame {frame!r} missing from the arm model of {path}")
        self.frame_id = self.model.getFrameId(frame)
        self.nq = self.model.nq
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.joint_names = [self.model.names[i] for i in range(1, self.model.njoints)]
        self.check_matches(mj_model)
        chain = list(self.model.supports[self.model.frames[self.frame_id].parentJoint])[1:]
        if chain != list(range(1, self.model.njoints)):
            raise assets.AssetError(
                f"{path}: joints {self.joint_names} are not all on the chain from the world to "
                f"the optical frame {frame!r}; the arm plant's qpos must be the arm's joints")

    @classmethod
    def from_scene(cls, scene_file: str | Path, frame: str = OPTICAL_FRAME) -> ArmKinematics:
        """The kinematics of the arm in a scene file, as MuJoCo compiles it."""
        return cls(scene_file, frame)

    def check_matches(self, mj_model: mujoco.MjModel) -> None:
        """Raise AssetError unless MuJoCo's qpos is exactly this model's joints, in order, all
        one-dof hinges or slides (the plant writes IK solutions straight into qpos)."""
        names = [mj_model.joint(i).name for i in range(mj_model.njnt)]
        scalar = all(int(t) in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
                     for t in mj_model.jnt_type)
        if names != self.joint_names or mj_model.nq != self.nq or not scalar:
            raise assets.AssetError(
                f"{self.source}: Pinocchio's joints {self.joint_names} (nq {self.nq}) are not "
                f"MuJoCo's qpos {names} (nq {mj_model.nq}); a scene for the arm plant may "
                "hold no joints but the arm's hinges, between the world and its optical frame")

    def forward(self, q: np.ndarray) -> np.ndarray:
        """wMc (4x4) of the optical frame at joint positions q (rad)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return np.asarray(self.data.oMf[self.frame_id].homogeneous)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """(6, nq) Jacobian mapping qdot to the optical frame's twist [v; w] expressed in c."""
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, self.frame_id, pin.LOCAL).copy()

    def joint_origins(self, q: np.ndarray) -> np.ndarray:
        """(nq + 1, 3) world positions of the joint origins and the optical frame (drawing)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pts = [self.data.oMi[i].translation for i in range(1, self.model.njoints)]
        pts.append(self.data.oMf[self.frame_id].translation)
        return np.array(pts)

    def inverse(self, wMc_target: np.ndarray, q_seed: np.ndarray, *, stages: int = 20,
                **kwargs) -> IKResult:
        """IK by continuation: the target is approached from the seed's own pose in `stages`
        steps along the SE(3) geodesic, so the solution stays on the seed's branch (elbow up,
        wrist down: pass the scene's home keyframe) instead of jumping to a distant one."""
        q = np.asarray(q_seed, dtype=float).copy()
        oMstart = pin.SE3(self.forward(q))
        oMtarget = pin.SE3(wMc_target[:3, :3].copy(), wMc_target[:3, 3].copy())
        delta = pin.log6(oMstart.actInv(oMtarget))
        result = None
        for k in range(1, stages + 1):
            oMk = oMstart * pin.exp6(delta * (k / stages))
            result = self._solve(oMk.homogeneous, q, **kwargs)
            q = result.q
        return result

    def _solve(self, wMc_target: np.ndarray, q_seed: np.ndarray, *, tol_m: float = 1e-10,
               tol_rad: float = 1e-10, max_iterations: int = 200, damping: float = 1e-8) -> IKResult:
        """Damped least-squares IK on SE(3) (Pinocchio's log6 error), from q_seed."""
        oMdes = pin.SE3(wMc_target[:3, :3].copy(), wMc_target[:3, 3].copy())
        q = np.asarray(q_seed, dtype=float).copy()
        err = np.full(6, np.inf)
        for it in range(1, max_iterations + 1):
            pin.framesForwardKinematics(self.model, self.data, q)
            cMdes = self.data.oMf[self.frame_id].actInv(oMdes)
            err = pin.log6(cMdes).vector
            if np.linalg.norm(err[:3]) < tol_m and np.linalg.norm(err[3:]) < tol_rad:
                break
            J = self.jacobian(q)
            J = -pin.Jlog6(cMdes.inverse()) @ J
            dq = -J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
            q = pin.integrate(self.model, q, dq)
        pos, rot = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
        ok = bool(pos < max(tol_m, 1e-8) and rot < max(tol_rad, 1e-8)
                  and np.all(q >= self.lower) and np.all(q <= self.upper))
        return IKResult(q=q, converged=ok, iterations=it, position_error_m=pos,
                        orientation_error_rad=rot)
