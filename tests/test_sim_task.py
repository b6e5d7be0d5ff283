"""The dm_control task, in the style of dm_control's suite tests: specs, finiteness, same-seed
determinism, warning-free stepping of every scene, status reporting, start poses."""

import cv2
import numpy as np
import pytest

from vsrl.sim import poses
from vsrl.sim.assets import SCENES, compile_scene
from vsrl.sim.status import Status
from vsrl.sim.task import SceneConfig, make_environment

TABLE1_START = ((0.688, -0.7, -0.5), (5.0, -5.0, 5.0))
TABLE2_START = ((0.6, -0.41, -0.5), (5.0, 40.0, -5.0))


def env_for(plant="arm", target="points", start=TABLE1_START, **kw):
    return make_environment(SceneConfig(plant=plant, target=target, start_xyz_o=start[0],
                                        start_rpy_deg=start[1], **kw))


def check_observation(env, obs):
    spec = env.observation_spec()
    assert set(obs) == set(spec)
    for name, s in spec.items():
        value = np.asarray(obs[name])
        assert value.shape == s.shape, name
        assert value.dtype == s.dtype, name
        if value.dtype.kind == "f":
            assert np.all(np.isfinite(value)), name


@pytest.mark.parametrize("plant,target", sorted(SCENES))
def test_every_scene_steps_one_second_of_random_commands_without_warnings(plant, target):
    env = env_for(plant, target)
    ts = env.reset()
    check_observation(env, ts.observation)
    rng = np.random.default_rng(7)
    physics = env.physics
    steps = int(round(1.0 / env.control_timestep()))
    for _ in range(steps):
        if plant == "arm":
            # Random joint-velocity commands straight to the actuators, within +-pi rad/s.
            env.task.plant.apply_twist = lambda phys, twist, dt: Status.OK
            physics.data.ctrl[:] = rng.uniform(-np.pi, np.pi, size=physics.model.nu)
            ts = env.step(np.zeros(6))
        else:
            ts = env.step(rng.uniform(-0.2, 0.2, size=6))
        check_observation(env, ts.observation)
        assert int(ts.observation["status"]) == Status.OK
    assert np.all(physics.data.warning.number == 0)


@pytest.mark.parametrize("plant", ["arm", "free"])
def test_start_pose_is_reached_in_the_paper_frame(plant):
    for xyz, rpy in (TABLE1_START, TABLE2_START):
        env = env_for(plant, start=(xyz, rpy))
        obs = env.reset().observation
        dp, dr = poses.pose_error(obs["camera_pose"], poses.pose_from_xyz_rpy(xyz, rpy))
        assert dp < 1e-8 and dr < 1e-6


def rollout(seed, n=25):
    env = env_for(width=160, height=120)
    ts = env.reset()
    rng = np.random.default_rng(seed)
    poses_, images = [], []
    for _ in range(n):
        ts = env.step(rng.uniform(-0.05, 0.05, size=6))
        poses_.append(ts.observation["camera_pose"].copy())
        images.append(ts.observation["image"].copy())
    return np.array(poses_), np.array(images)


def test_same_seed_gives_the_same_trajectory():
    p1, i1 = rollout(3)
    p2, i2 = rollout(3)
    p3, _ = rollout(4)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(i1, i2)
    assert np.abs(p1 - p3).max() > 1e-4


# Per-iteration camera steps of the size the controllers send on the paper's clock: NN-RL
# actions (1 deg about x, then about y: an action switch) and a large IBVS step.
ACTION_WX = np.array([0, 0, 0, np.radians(1.0), 0, 0])
ACTION_WY = np.array([0, 0, 0, 0, -np.radians(1.0), 0])
IBVS_STEP = np.array([0.01, -0.02, 0.03, np.radians(0.5), np.radians(-0.7), np.radians(1.0)])


@pytest.mark.parametrize("plant", ["arm", "free"])
def test_twist_moves_the_camera_as_commanded_on_the_paper_clock(plant):
    """One 1 s iteration moves the camera by the commanded twist: translation and rotation
    each within 3 % (the arm re-maps the twist every few 50 ms sub-steps)."""
    env = env_for(plant, control_dt=1.0, physics_substeps=20)
    env.task.render_images = False
    obs0 = env.reset().observation
    for step in [ACTION_WX] * 2 + [ACTION_WY] * 2 + [IBVS_STEP] * 3:
        obs1 = env.step(step / 1.0).observation
        moved, wanted = poses.displacement_twist(obs0["camera_pose"], obs1["camera_pose"]), step
        for part in (slice(0, 3), slice(3, 6)):
            size = np.linalg.norm(wanted[part])
            if size > 0:
                assert np.linalg.norm(moved[part] - wanted[part]) < 0.03 * size, (step, part)
            else:
                assert np.linalg.norm(moved[part]) < 0.03 * np.linalg.norm(wanted), (step, part)
        obs0 = obs1


def test_free_camera_integrates_thousands_of_twists_without_leaving_se3():
    """The free camera's pose after 5000 iterations of a screw motion equals the closed form
    wMc0 exp(5000 dt xi) to 1e-9 and stays a rotation to 1e-12 (it is re-projected through
    MuJoCo's unit quaternion every iteration, not re-orthonormalised by SVD)."""
    import pinocchio as pin

    env = env_for("free", control_dt=1.0, physics_substeps=20)
    env.task.render_images = False
    start = env.reset().observation["camera_pose"]
    xi = np.array([0.001, -0.0005, 0.0002, np.radians(0.3), np.radians(-0.2), np.radians(0.5)])
    n = 5000
    for _ in range(n):
        pose = env.step(xi).observation["camera_pose"]
    R = pose[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    expected = start @ pin.exp6(xi * n).homogeneous  # constant twist: one exponential
    np.testing.assert_allclose(pose, expected, atol=1e-9)


def test_free_camera_pose_update_equals_a_full_forward():
    """A kinematic scene recomputes only its position stages after a step
    (ServoPhysics.update_poses); the observed pose and the rendered image are those of a full
    mj_forward, bit for bit."""
    env = env_for("free", control_dt=1.0, physics_substeps=20)
    env.reset()
    physics, camera = env.physics, env.task.camera
    assert physics.kinematic
    for step in (IBVS_STEP, ACTION_WX):
        obs = env.step(step).observation
        data = physics.data
        fields = [np.array(getattr(data, f)) for f in ("site_xpos", "site_xmat", "geom_xpos",
                                                        "geom_xmat", "cam_xpos", "cam_xmat", "light_xpos")]
        physics.forward()
        for f, before in zip(("site_xpos", "site_xmat", "geom_xpos", "geom_xmat", "cam_xpos",
                              "cam_xmat", "light_xpos"), fields):
            np.testing.assert_array_equal(getattr(data, f), before, err_msg=f)
        np.testing.assert_array_equal(camera.render(), obs["image"])


def test_twist_is_tracked_at_the_camera_frame_rate_after_the_servo_settles():
    """At 0.04 s the joint servos' lag (a few ms) shows in the first iteration of a new
    command; after it the camera moves as commanded within 3 %, rotation and translation."""
    env = env_for("arm", control_dt=0.04, physics_substeps=20)
    env.task.render_images = False
    obs0 = env.reset().observation
    for k in range(4):
        obs1 = env.step(IBVS_STEP / 0.04).observation
        if k:
            moved = poses.displacement_twist(obs0["camera_pose"], obs1["camera_pose"])
            wanted = IBVS_STEP
            for part in (slice(0, 3), slice(3, 6)):
                assert np.linalg.norm(moved[part] - wanted[part]) < 0.03 * np.linalg.norm(wanted[part])
        obs0 = obs1


def test_greyscale_low_resolution_observation():
    env = env_for(target="blobs", width=177, height=144, greyscale=True)
    obs = env.reset().observation
    assert obs["image"].shape == (144, 177) and obs["image"].dtype == np.uint8
    check_observation(env, obs)


def test_invalid_command_is_reported_and_stops_the_arm():
    env = env_for()
    env.reset()
    env.step(np.full(6, 0.02))
    ts = env.step(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert int(ts.observation["status"]) == Status.INVALID_COMMAND
    assert np.all(env.physics.data.ctrl == 0)


def test_physics_error_ends_the_episode_with_a_status():
    env = env_for()
    env.reset()
    env.physics.data.qvel[0] = np.inf  # MuJoCo warns (bad qvel) and resets the state
    ts = env.step(np.zeros(6))
    assert int(ts.observation["status"]) == Status.PHYSICS_ERROR
    assert ts.last()


def test_image_larger_than_the_renderer_allows_is_an_error():
    with pytest.raises(ValueError, match="exceeds"):
        env_for(width=4000, height=3000).reset()


def count_dark_discs(image):
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    _, mask = cv2.threshold(grey, 60, 255, cv2.THRESH_BINARY_INV)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask)
    h, w = grey.shape
    count = 0
    for x, y, bw, bh, area in stats[1:]:
        inside = x > 0 and y > 0 and x + bw < w and y + bh < h
        discish = 0.6 < bw / bh < 1.6 and area > 0.6 * bw * bh and 20 < area < 5000
        count += bool(inside and discish)
    return count


def test_wrist_views_at_the_table_poses(tmp_path):
    """Writes the views as <tmp_path>/*.png; Table 1's start sees all four points, Table 2's fewer than 3."""
    counts = {}
    for name, start in [("table1_initial", TABLE1_START), ("table2_initial", TABLE2_START),
                        ("desired", ((0.8, -0.6, 0.0), (0.0, 0.0, 0.0)))]:
        env = env_for(start=start)
        image = env.reset().observation["image"]
        cv2.imwrite(str(tmp_path / f"{name}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        counts[name] = count_dark_discs(image)
    assert counts["table1_initial"] == 4
    assert counts["desired"] == 4
    assert counts["table2_initial"] < 3


def test_scenes_compile_with_named_elements():
    import mujoco

    for plant, target in SCENES:
        model = compile_scene(plant, target)
        for objtype, count in [(mujoco.mjtObj.mjOBJ_BODY, model.nbody),
                               (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
                               (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
                               (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
                               (mujoco.mjtObj.mjOBJ_CAMERA, model.ncam)]:
            for i in range(1 if objtype == mujoco.mjtObj.mjOBJ_BODY else 0, count):
                assert mujoco.mj_id2name(model, objtype, i), (plant, target, objtype, i)
        assert model.ncam == 1 and model.camera(0).name == "wrist_camera"
