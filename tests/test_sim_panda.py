"""The 7-DOF Franka Panda behind the same arm protocol as the UR5: Pinocchio = MuJoCo on the
scene's own arm, IK to the poses of Tables 1-2, the wrist camera's view, velocity tracking, the
redundant DLS mapping's null-space rule, and kinematics taken from a custom scene's own arm."""

import re
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from test_sim_kinematics import assert_ik_reaches_healthily
from test_sim_kinematics import mujoco_optical_pose as optical_pose
from vsrl.sim import arms, assets, poses
from vsrl.sim.kinematics import ArmKinematics
from vsrl.sim.status import Status
from vsrl.sim.task import SceneConfig, make_environment
from vsrl.sim.twist_mapping import TwistMappingConfig, map_twist, nullspace_motion
from vsrl.vision import detect_blobs

PANDA = arms.get_arm("panda")
DESIRED = ((0.8, -0.6, 0.0), (0.0, 0.0, 0.0))
TABLE1_START = ((0.688, -0.7, -0.5), (5.0, -5.0, 5.0))
TABLE2_START = ((0.6, -0.41, -0.5), (5.0, 40.0, -5.0))
OD = poses.pose_from_xyz_rpy(*DESIRED)


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics.from_scene(PANDA.scene_path("points"))


@pytest.fixture(scope="module")
def mj():
    model = assets.compile_scene("arm", "points", robot="panda")
    return model, mujoco.MjData(model)


def paper_world(model, data):
    mujoco.mj_forward(model, data)
    sid = model.site("paper_world").id
    return poses.make_pose(data.site_xmat[sid].reshape(3, 3), data.site_xpos[sid])


def random_configs(kin, n, seed):
    return np.random.default_rng(seed).uniform(kin.lower, kin.upper, size=(n, kin.nq))


def test_registry_names_the_arms_and_rejects_unknown_ones():
    assert arms.known_arms() == ["panda", "ur5"]
    with pytest.raises(ValueError, match="known robots: \\['panda', 'ur5'\\]"):
        arms.get_arm("kuka")
    with pytest.raises(ValueError, match="robot must be one of"):
        SceneConfig(robot="kuka")
    assert assets.scene_path("arm", "blobs", "panda") == PANDA.scene_path("blobs")
    assert assets.scene_path("free", "points", "panda") == assets.scene_path("free", "points")


def test_qpos_is_the_seven_arm_joints(kin, mj):
    model, _ = mj
    assert model.nq == model.nu == 7  # no finger joints
    assert kin.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert kin.joint_names == [model.joint(i).name for i in range(model.njnt)]
    np.testing.assert_array_equal(kin.lower, model.jnt_range[:, 0])
    np.testing.assert_array_equal(kin.upper, model.jnt_range[:, 1])


def test_optical_frame_pose_matches_mujoco(kin, mj):
    model, data = mj
    worst_p = worst_r = 0.0
    for q in random_configs(kin, 50, seed=0):
        M_pin, M_mj = kin.forward(q), optical_pose(model, data, q)
        worst_p = max(worst_p, np.abs(M_pin[:3, 3] - M_mj[:3, 3]).max())
        worst_r = max(worst_r, np.linalg.norm(pin.log3(M_pin[:3, :3].T @ M_mj[:3, :3])))
    assert worst_p < 1e-9 and worst_r < 1e-9


def test_optical_frame_and_camera_conventions(mj):
    model, data = mj
    data.qpos[:] = model.key("home").qpos
    mujoco.mj_forward(model, data)  # camera poses come from mj_camlight, not mj_kinematics
    R_site = data.site("optical_frame").xmat.reshape(3, 3)
    R_cam = data.cam("wrist_camera").xmat.reshape(3, 3)
    # The MuJoCo camera is the optical frame turned by pi about x (it looks along its -z).
    np.testing.assert_allclose(R_cam, R_site @ np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(data.cam("wrist_camera").xpos, data.site("optical_frame").xpos,
                               atol=1e-12)
    cam = model.camera("wrist_camera")
    assert cam.fovy[0] == 45.0 and list(model.cam_resolution[cam.id]) == [640, 480]
    # z_c along the flange axis: the optical centre lies 0.04 m past the flange on it.
    flange = data.site("flange")
    offset = data.site("optical_frame").xpos - flange.xpos
    np.testing.assert_allclose(offset, 0.04 * R_site[:, 2], atol=1e-12)


def test_jacobian_matches_finite_differences_of_mujoco(kin, mj):
    model, data = mj
    h = 1e-6
    for q in random_configs(kin, 20, seed=1):
        J = kin.jacobian(q)
        M_0 = pin.SE3(optical_pose(model, data, q))
        J_fd = np.zeros_like(J)
        for i in range(kin.nq):
            dq = np.zeros(kin.nq)
            dq[i] = h
            M_plus = pin.SE3(optical_pose(model, data, q + dq))
            M_minus = pin.SE3(optical_pose(model, data, q - dq))
            J_fd[:, i] = (pin.log6(M_0.actInv(M_plus)).vector
                          - pin.log6(M_0.actInv(M_minus)).vector) / (2 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-6)


@pytest.mark.parametrize("pose", [DESIRED, TABLE1_START, TABLE2_START],
                         ids=["desired", "table1", "table2"])
def test_ik_reaches_the_paper_poses_from_home(kin, mj, pose):
    model, data = mj
    assert_ik_reaches_healthily(kin, paper_world(model, data) @ poses.pose_from_xyz_rpy(*pose),
                                model.key("home").qpos)


def test_home_keyframe_puts_the_camera_at_the_desired_pose(kin, mj):
    model, data = mj
    target = paper_world(model, data) @ OD
    dp, dr = poses.pose_error(kin.forward(model.key("home").qpos), target)
    assert dp < 1e-6 and dr < 1e-4  # the keyframe is written with 6 decimals


def blob_centroids(robot):
    env = make_environment(SceneConfig(robot=robot, start_xyz_o=DESIRED[0],
                                       start_rpy_deg=DESIRED[1]))
    obs = env.reset().observation
    centroids, _ = detect_blobs(obs["image"], threshold=60, min_area=3)
    return np.array(sorted(map(tuple, centroids)))


def test_wrist_camera_sees_all_four_points_at_the_desired_pose():
    panda = blob_centroids("panda")
    assert panda.shape == (4, 2)
    # Same optical frame as the UR5's: the same image, so the arm hides nothing.
    np.testing.assert_allclose(panda, blob_centroids("ur5"), atol=0.5)
    assert panda.min() > 100 and panda[:, 0].max() < 540 and panda[:, 1].max() < 380


ACTION_WX = np.array([0, 0, 0, np.radians(1.0), 0, 0])
ACTION_WY = np.array([0, 0, 0, 0, -np.radians(1.0), 0])
IBVS_STEP = np.array([0.01, -0.02, 0.03, np.radians(0.5), np.radians(-0.7), np.radians(1.0)])


@pytest.mark.parametrize("start", [TABLE1_START, TABLE2_START], ids=["table1", "table2"])
def test_twist_moves_the_camera_as_commanded_on_the_paper_clock(start):
    """As for the UR5 (tests/test_sim_task.py): one 1 s iteration of 20 x 50 ms steps moves the
    camera by the commanded twist within 3 %, null-space motion included."""
    env = make_environment(SceneConfig(robot="panda", start_xyz_o=start[0],
                                       start_rpy_deg=start[1]))
    env.task.render_images = False
    obs0 = env.reset().observation
    for step in [ACTION_WX] * 2 + [ACTION_WY] * 2 + [IBVS_STEP] * 3:
        obs1 = env.step(step).observation
        assert int(obs1["status"]) == Status.OK
        moved = poses.displacement_twist(obs0["camera_pose"], obs1["camera_pose"])
        for part in (slice(0, 3), slice(3, 6)):
            size = np.linalg.norm(step[part])
            scale = size if size > 0 else np.linalg.norm(step)
            assert np.linalg.norm(moved[part] - step[part]) < 0.03 * scale, (step, part)
        obs0 = obs1
    assert np.all(env.physics.data.warning.number == 0)


def pbvs_twist(oMc, gain=0.3):
    """Camera-frame PBVS: gain * log6(cMc*) per second."""
    cMd = poses.inverse(oMc) @ OD
    return gain * np.asarray(pin.log6(pin.SE3(cMd[:3, :3].copy(), cMd[:3, 3].copy())).vector)


def test_pbvs_from_table2_converges_with_joints_clear_of_their_limits():
    env = make_environment(SceneConfig(robot="panda", start_xyz_o=TABLE2_START[0],
                                       start_rpy_deg=TABLE2_START[1]))
    env.task.render_images = False
    kin = env.task.plant.kinematics
    margin = env.task.plant.mapping.limit_margin_rad
    ts = env.reset()
    for _ in range(60):
        ts = env.step(pbvs_twist(ts.observation["camera_pose"]))
        q = ts.observation["joint_positions"]
        assert int(ts.observation["status"]) == Status.OK
        assert np.all(q > kin.lower + margin) and np.all(q < kin.upper - margin)
    dp, dr = poses.pose_error(ts.observation["camera_pose"], OD)
    assert dp < 1e-4 and dr < 1e-2


# -- the redundant DLS mapping ------------------------------------------------------------------

CFG = TwistMappingConfig(max_joint_speed=PANDA.max_joint_speed)


def test_nullspace_term_leaves_the_camera_twist_unchanged(kin):
    rng = np.random.default_rng(3)
    home = np.array([0.0, 0.583424, 0.0, -2.461795, 0.0, 3.045219, 0.0])
    cap = CFG.nullspace_speed_fraction * CFG.max_joint_speed
    for q in rng.uniform(kin.lower + 0.3, kin.upper - 0.3, size=(30, 7)):
        J = kin.jacobian(q)
        if np.linalg.cond(J) > CFG.cond_soft:
            continue
        twist = rng.uniform(-0.02, 0.02, 6)
        plain = map_twist(twist, J, q, kin.lower, kin.upper, CFG)
        with_null = map_twist(twist, J, q, kin.lower, kin.upper, CFG, q_rest=home)
        if with_null.status != Status.OK or with_null.scale != plain.scale:
            continue  # a speed-limit rescale or a limit halt: compared elsewhere
        np.testing.assert_allclose(J @ with_null.qdot, J @ plain.qdot, atol=1e-9)
        null = nullspace_motion(J, q, home, CFG)
        assert np.max(np.abs(null)) <= cap * (1 + 1e-12)
        np.testing.assert_allclose(J @ null, 0.0, atol=1e-12)
        # It descends |q - q_rest|^2 (N is a projector, so e^T N e >= 0).
        assert null @ (home - q) >= -1e-15


def test_nullspace_term_is_absent_for_six_joints():
    rng = np.random.default_rng(4)
    J = rng.normal(size=(6, 6))
    q = rng.uniform(-1, 1, 6)
    twist = rng.uniform(-0.05, 0.05, 6)
    lower, upper = np.full(6, -6.0), np.full(6, 6.0)
    a = map_twist(twist, J, q, lower, upper, CFG)
    b = map_twist(twist, J, q, lower, upper, CFG, q_rest=np.zeros(6))
    np.testing.assert_array_equal(a.qdot, b.qdot)
    assert np.all(nullspace_motion(J, q, np.zeros(6), CFG) == 0.0)


def test_zero_twist_converges_to_rest_posture_without_moving_the_camera():
    """Held at a Table 2 start with a zero twist, the null-space motion alone brings the arm
    to the posture of its self-motion manifold nearest home: |q - q_home| never grows (but for
    the servo's lag), each joint speed stays under the cap, and the camera stays put (it moves
    only through that lag and second-order terms: measured 0.17 mm / 0.06 deg for good)."""
    env = make_environment(SceneConfig(robot="panda", start_xyz_o=TABLE2_START[0],
                                       start_rpy_deg=TABLE2_START[1]))
    env.task.render_images = False
    ts = env.reset()
    home = env.task.plant.home_qpos(env.physics)
    cap = env.task.plant.mapping.nullspace_speed_fraction * PANDA.max_joint_speed
    oMc0 = ts.observation["camera_pose"]
    dist = [np.linalg.norm(ts.observation["joint_positions"] - home)]
    for _ in range(30):
        ts = env.step(np.zeros(6))
        assert int(ts.observation["status"]) == Status.OK
        assert np.max(np.abs(env.task.plant.last_command.qdot)) <= cap * (1 + 1e-9)
        dist.append(np.linalg.norm(ts.observation["joint_positions"] - home))
    assert np.all(np.diff(dist) <= 1e-6)
    assert dist[-1] < dist[0] - 0.05  # 2.18 -> 2.08 rad: most of the gap is not self-motion
    assert abs(dist[-1] - dist[-2]) < 1e-4  # settling (1e-5 rad per iteration after 30)
    dp, dr = poses.pose_error(ts.observation["camera_pose"], oMc0)
    assert dp < 1e-3 and dr < 0.1


# -- kinematics from the scene's own arm ----------------------------------------------------------

def custom_scene(tmp_path, edit):
    """A copy of the UR5 points scene with its arm file edited by `edit(text) -> text`."""
    for name in ("world.xml", "target_points.xml", "scene_arm_points.xml"):
        shutil.copy(arms.MODELS_DIR / name, tmp_path / name)
    arm = edit((arms.MODELS_DIR / "ur5_arm.xml").read_text())
    (tmp_path / "ur5_arm.xml").write_text(arm)
    return tmp_path / "scene_arm_points.xml"


def longer_forearm(text):
    out = text.replace('<body name="wrist_1_link" pos="0 0 0.39225"',
                       '<body name="wrist_1_link" pos="0 0 0.45"')
    assert out != text
    return out


def test_custom_scene_gets_its_kinematics_from_its_own_arm(tmp_path):
    path = custom_scene(tmp_path, longer_forearm)
    kin = ArmKinematics.from_scene(path)
    model = assets.compile_scene("arm", "points", path=path)
    data = mujoco.MjData(model)
    builtin = ArmKinematics()
    rng = np.random.default_rng(5)
    for q in rng.uniform(-np.pi, np.pi, size=(50, 6)):
        M_pin, M_mj = kin.forward(q), optical_pose(model, data, q)
        assert np.abs(M_pin[:3, 3] - M_mj[:3, 3]).max() < 1e-9
        assert np.linalg.norm(pin.log3(M_pin[:3, :3].T @ M_mj[:3, :3])) < 1e-9
    q = rng.uniform(-np.pi, np.pi, 6)
    assert np.abs(builtin.forward(q)[:3, 3] - kin.forward(q)[:3, 3]).max() > 1e-3
    # The task builds the plant from the same file as the physics.
    env = make_environment(SceneConfig(model_file=str(path), start_xyz_o=TABLE1_START[0],
                                       start_rpy_deg=TABLE1_START[1]))
    obs = env.reset().observation
    plant = env.task.plant
    assert plant.kinematics.source == path
    dp, dr = poses.pose_error(plant.kinematics.forward(obs["joint_positions"]),
                              plant.camera_pose(env.physics))
    assert dp < 1e-9 and dr < 1e-7


@pytest.mark.parametrize("joint", ['<freejoint name="box_free"/>',
                                   '<joint name="box_hinge" axis="0 0 1"/>'])
def test_scene_with_joints_besides_the_arm_is_refused(tmp_path, joint):
    def extra_joint(text):
        body = (f'<body name="box" pos="1 1 1">{joint}<geom type="box" size="0.05 0.05 0.05" '
                'contype="0" conaffinity="0"/></body>')
        return re.sub(r"(<worldbody>)", lambda m: m.group(1) + body, text, count=1)

    path = custom_scene(tmp_path, extra_joint)
    with pytest.raises(assets.AssetError, match="optical frame"):
        ArmKinematics.from_scene(path)


@pytest.mark.parametrize("task,start", [("6_1_1_ideal_qlearning", "Table 1"),
                                        ("6_2_1_calibration", "Table 2")])
def test_the_hybrid_servos_the_panda_to_convergence_from_the_paper_starts(task, start):
    """scene.robot = "panda" on the Section 6 tasks (exact features, so no render: fast). From
    Table 2 only two points are in view, so the hybrid's NN-RL step must bring them in first."""
    from servo_helpers import run_config

    text = (Path(__file__).resolve().parents[1] / "tasks" / f"{task}.toml").read_text()
    result, arrays, dp, dr = run_config(text, ['scene.robot="panda"', 'features.source="exact"'])
    print(f"\n{start}: {result.status} after {result.iterations} iterations, "
          f"final error {dp * 1e3:.2f} mm / {dr:.3f} deg")
    assert result.status == "converged", result.status
    assert result.iterations < 1500 and dp < 0.01
