"""Pinocchio's arm model against MuJoCo's: poses and Jacobians of the optical frame."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from vsrl.sim import assets, poses
from vsrl.sim.kinematics import ArmKinematics


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics.from_scene(assets.scene_path("arm", "points"))


@pytest.fixture(scope="module")
def mj():
    model = assets.compile_scene("arm", "points")
    return model, mujoco.MjData(model)


def assert_ik_reaches_healthily(kin, target, q_seed):
    """IK from ``q_seed`` reaches ``target`` (1e-9 m, 1e-7 deg) away from singularities
    (condition number < 30) and joint limits (0.3 rad margin)."""
    res = kin.inverse(target, q_seed)
    assert res.converged
    dp, dr = poses.pose_error(kin.forward(res.q), target)
    assert dp < 1e-9 and dr < 1e-7
    sv = np.linalg.svd(kin.jacobian(res.q), compute_uv=False)
    assert sv[0] / sv[-1] < 30
    assert np.all(res.q > kin.lower + 0.3) and np.all(res.q < kin.upper - 0.3)


def mujoco_optical_pose(model, data, q):
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    sid = model.site("optical_frame").id
    return poses.make_pose(data.site_xmat[sid].reshape(3, 3), data.site_xpos[sid])


def random_configs(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, size=(n, 6))


def test_joint_order_matches(kin, mj):
    model, _ = mj
    assert kin.joint_names == [model.joint(i).name for i in range(model.njnt)]


def test_optical_frame_pose_matches_mujoco(kin, mj):
    model, data = mj
    worst_p, worst_r = 0.0, 0.0
    for q in random_configs(50):
        M_pin = kin.forward(q)
        M_mj = mujoco_optical_pose(model, data, q)
        worst_p = max(worst_p, np.abs(M_pin[:3, 3] - M_mj[:3, 3]).max())
        dR = M_pin[:3, :3].T @ M_mj[:3, :3]
        worst_r = max(worst_r, np.linalg.norm(pin.log3(dR)))
    assert worst_p < 1e-9
    assert worst_r < 1e-9


def test_jacobian_matches_finite_differences_of_mujoco(kin, mj):
    model, data = mj
    h = 1e-6
    for q in random_configs(50, seed=1):
        J = kin.jacobian(q)
        J_fd = np.zeros_like(J)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            M_minus = pin.SE3(mujoco_optical_pose(model, data, q - dq))
            M_plus = pin.SE3(mujoco_optical_pose(model, data, q + dq))
            # Twist in the local frame at q: log of the relative motion, centred difference.
            M_0 = pin.SE3(mujoco_optical_pose(model, data, q))
            J_fd[:, i] = (pin.log6(M_0.actInv(M_plus)).vector
                          - pin.log6(M_0.actInv(M_minus)).vector) / (2 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-6)


def test_ik_reaches_paper_poses_on_the_home_branch(kin, mj):
    model, data = mj
    mujoco.mj_forward(model, data)
    sid = model.site("paper_world").id
    wMo = poses.make_pose(data.site_xmat[sid].reshape(3, 3), data.site_xpos[sid])
    home = model.key("home").qpos
    for xyz, rpy in [((0.8, -0.6, 0.0), (0, 0, 0)),  # Tables 1-2 desired
                     ((0.688, -0.7, -0.5), (5, -5, 5)),  # Table 1 initial
                     ((0.6, -0.41, -0.5), (5, 40, -5))]:  # Table 2 initial
        assert_ik_reaches_healthily(kin, wMo @ poses.pose_from_xyz_rpy(xyz, rpy), home)


def test_ur5_kinematics_are_the_same_from_its_arm_file_and_from_every_scene(kin):
    """The UR5's numbers do not depend on which file Pinocchio reads: its arm file alone (what
    vsrl used before kinematics came from the scene) and both scenes give bit-identical poses and
    Jacobians, so every UR5 trajectory is unchanged."""
    others = [ArmKinematics(), ArmKinematics.from_scene(assets.scene_path("arm", "blobs"))]
    for q in random_configs(50, seed=2):
        for other in others:
            np.testing.assert_array_equal(other.forward(q), kin.forward(q))
            np.testing.assert_array_equal(other.jacobian(q), kin.jacobian(q))


def test_pose_rpy_round_trip(rng):
    for _ in range(20):
        xyz = rng.uniform(-1, 1, 3)
        rpy = rng.uniform([-170, -80, -170], [170, 80, 170])
        M = poses.pose_from_xyz_rpy(xyz, rpy)
        xyz2, rpy2 = poses.xyz_rpy_from_pose(M)
        np.testing.assert_allclose(xyz2, xyz, atol=1e-12)
        np.testing.assert_allclose(rpy2, rpy, atol=1e-9)
    # R = Rz(yaw) Ry(pitch) Rx(roll)
    M = poses.pose_from_xyz_rpy([0, 0, 0], [0, 90, 0])
    np.testing.assert_allclose(M[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-12)
