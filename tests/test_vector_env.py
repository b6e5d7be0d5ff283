"""The batched free-camera environment (vsrl.rl.vector_env, vsrl.rl.vector_servo) against the
single one: for N = 1 and for every member of N = 64, the same trajectory (camera poses, pixels,
rewards, terminations) as ServoGymEnv / ServoEnv on the same task and seed, to 1e-9; and the
batched IBVS / PBVS laws against the single controllers."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from gymnasium.vector import AutoresetMode

from vsrl.control.batch_ibvs import BatchIBVS, ibvs as batch_ibvs
from vsrl.control.batch_pbvs import pbvs as batch_pbvs, pose_error_from_poses
from vsrl.control.ibvs import IBVS, IBVSConfig
from vsrl.control.observation import ServoObservation
from vsrl.control.pbvs import PBVS
from vsrl.rl import observation_encoding as obs_enc
from vsrl.rl.gym_env import ServoGymEnv, load_task
from vsrl.rl.vector_env import VectorServoEnv
from vsrl.rl.vector_servo import BatchServo, run_controller
from vsrl.servo import registry
from vsrl.servo.config import ConfigError
from vsrl.servo.env import ServoEnv
from vsrl.sim.batch_free_camera import integrate, se3_exp

TOL = 1e-9
#: Section 6.3's disturbances (noise 10 px, calibration error) on the free camera, exact features
#: and true depths (the batch does not run PnP), a gain that converges within the test's steps.
NOISY = ["scene.plant=\"free\"", "features.source=\"exact\"", "depth.mode=\"true\"",
         "depth.factor=0.8", "ibvs.lam=0.15", "controller.tolerance_px=25.0"]
TASK_63 = "tasks/6_3_ibvs.toml"
WIDE = "tasks/wide.toml"


def _same(a, b, what, tol=TOL):
    """Equal to tol, NaN where the other is NaN."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    ok = ~np.isnan(a)
    assert np.allclose(a[ok], b[ok], rtol=0.0, atol=tol), (what, np.abs(a[ok] - b[ok]).max())


#: The float32 observations: pixels equal to 1e-9 may still round to neighbouring float32 values.
OBS_TOL = 1e-6


# -- geometry ---------------------------------------------------------------------------------

def test_exponential_map_is_pinocchios_exp6_and_small_angles_are_exact():
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(200, 6)) * np.array([0.3] * 3 + [1.0] * 3)
    xi[:50, 3:] *= 1e-7  # the series branch
    xi[50:60, 3:] = 0.0
    dR, dp = se3_exp(xi)
    for k in range(len(xi)):
        M = pin.exp6(xi[k])
        assert np.allclose(dR[k], M.rotation, atol=1e-14) and np.allclose(dp[k], M.translation, atol=1e-14)
    R, p = integrate(np.broadcast_to(np.eye(3), (200, 3, 3)), np.zeros((200, 3)), xi, 0.5)
    assert np.allclose(R, se3_exp(0.5 * xi)[0], atol=1e-15)


@pytest.mark.parametrize("shape", ["box", "shell"])
def test_batched_start_draws_are_the_single_draws(shape):
    """Each member's start and attempt count are draw_valid's on a generator seeded the same,
    the redraws included (a margin that refuses some draws)."""
    from vsrl.sim import batch_start, start_distribution as sd
    from vsrl.sim.poses import pose_from_xyz_rpy

    geometry = BatchServo(load_task(WIDE)[0], 1).geometry
    dist = sd.StartBox((0.1, 0.1, 0.2), (10.0, 10.0, 30.0)) if shape == "box" else sd.StartShell(
        distance_m=(0.3, 0.9), elevation_deg=(5.0, 40.0), roll_deg=(-90.0, 60.0), tilt_deg=8.0)
    start = pose_from_xyz_rpy([0.7, -0.65, -0.2], [4.0, -3.0, 8.0])
    kw = dict(start_oMc=start, desired_oMc=geometry.desired_oMc, points_o=geometry.points_o,
              intrinsics=geometry.intrinsics, margin_px=60.0, max_attempts=100)
    R, p, attempts = batch_start.draw_valid(dist, [np.random.default_rng(s) for s in range(200)], **kw)
    assert attempts.max() > 1
    for s in range(200):
        oMc, n = sd.draw_valid(dist, np.random.default_rng(s), **kw)
        assert n == attempts[s]
        assert np.allclose(R[s], oMc[:3, :3], atol=1e-13) and np.allclose(p[s], oMc[:3, 3], atol=1e-13)


def test_member_streams_are_servoenvs():
    from vsrl.rl.vector_servo import _stream

    for seed in (0, 1, 12345):
        for child in (0, 4):
            assert np.array_equal(_stream(seed, child).random(8), ServoEnv._stream(seed, child).random(8))


def test_the_batch_measures_the_goal_servoenv_measures_and_refuses_what_it_cannot_batch():
    cfg, src = load_task(TASK_63, NOISY + ['run.rerun="off"'])
    env = ServoEnv(cfg, src)
    batch = BatchServo(cfg, 3, src)
    _same(batch.uv_desired, env.uv_desired, "s*")
    _same(batch.Z_desired, env.Z_desired, "Z*")
    env.close()
    for key, value in [("scene.plant", '"arm"'), ("features.source", '"pixels"'),
                       ("features.latency_iterations", "1"), ("features.drop_probability", "0.1"),
                       ("features.filter_iterations", "2"), ("occluder.enabled", "true")]:
        cfg, src = load_task(TASK_63, NOISY + [f"{key}={value}"])
        with pytest.raises(ConfigError, match=key):
            BatchServo(cfg, 2, src)


# -- the gym environment: random actions --------------------------------------------------------

def _single_rollout(env: ServoGymEnv, seed: int, actions: np.ndarray, mode: AutoresetMode):
    """What member `seed` of a vector env sees for its column of `actions` (T, 6): per step
    (observation, reward, terminated, truncated, camera pose, pixels), with autoreset."""
    obs, _ = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, env.servo._last.camera_pose, env.servo._last.features.uv)]
    restart = False
    for a in actions:
        if restart and mode == AutoresetMode.NEXT_STEP:
            obs, _ = env.reset()
            out.append((obs, 0.0, False, False, env.servo._last.camera_pose, env.servo._last.features.uv))
            restart = False
            continue
        obs, r, term, trunc, _ = env.step(a)
        row = (obs, r, term, trunc, env.servo._last.camera_pose, env.servo._last.features.uv)
        restart = term or trunc
        if restart and mode == AutoresetMode.SAME_STEP:
            obs, _ = env.reset()
            row = (obs, r, term, trunc, env.servo._last.camera_pose, env.servo._last.features.uv)
            restart = False
        out.append(row)
    return out


def _compare_random(task, overrides, n_envs, steps, *, observation, reward, mode, seed=100,
                    max_steps=12, members=None, action="twist", goal="converge", statuses=None):
    kw = dict(observation=observation, action=action, reward=reward, max_steps=max_steps, goal=goal)
    venv = VectorServoEnv(task, n_envs, overrides, autoreset_mode=mode, **kw)
    single = ServoGymEnv(task, overrides, **kw)
    rng = np.random.default_rng(7)
    actions = (rng.integers(0, 4, size=(steps, n_envs)) if action == "discrete"
               else rng.uniform(-1, 1, size=(steps, n_envs, 6)).astype(np.float32))
    obs, _ = venv.reset(seed=seed)
    rows = [(obs, np.zeros(n_envs), np.zeros(n_envs, bool), np.zeros(n_envs, bool),
             venv.camera_pose, venv.servo.uv.copy())]
    for t in range(steps):
        obs, r, term, trunc, info = venv.step(actions[t])
        rows.append((obs, r, term, trunc, venv.camera_pose, venv.servo.uv.copy()))
        assert info["_status"].all()
        if statuses is not None:
            ended = info.get("final_info", info)  # SAME_STEP: info is the next episode's
            statuses.update(ended["status"][term | trunc].tolist())
    ends = 0
    for i in (range(n_envs) if members is None else members):
        ref = _single_rollout(single, seed + i, actions[:, i], mode)
        for t, (o, r, te, tr, pose, uv) in enumerate(ref):
            vo, vr, vte, vtr, vpose, vuv = rows[t]
            _same(vpose[i], pose, f"pose member {i} step {t}")
            _same(vuv[i], uv, f"pixels member {i} step {t}")
            if isinstance(o, dict):
                for key in o:
                    _same(vo[key][i], o[key], f"observation {key} member {i} step {t}", OBS_TOL)
            else:
                _same(vo[i], o, f"observation member {i} step {t}", OBS_TOL)
            assert abs(vr[i] - r) <= TOL, (i, t, vr[i], r)
            assert (vte[i], vtr[i]) == (te, tr), (i, t)
            ends += te or tr
    single.close()
    return ends


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_one_member_is_the_single_gym_env_with_autoreset(mode):
    seen = set()
    ends = _compare_random(TASK_63, NOISY + ["controller.lost_target_iterations=3"], 1, 30,
                           observation="features", reward="dense", mode=mode, max_steps=8,
                           statuses=seen)
    assert ends >= 2  # episodes ended and were restarted within the run
    assert "target_lost" in seen


def test_discrete_actions_and_the_area1_goal_match_the_single_gym_env():
    """The paper's four NN-RL actions, Eq 18 and goal "area1" from Table 1's start."""
    seen = set()
    _compare_random(TASK_63, NOISY + ["controller.lost_target_iterations=3"], 3, 30,
                    observation="grid", reward="eq18", mode=AutoresetMode.NEXT_STEP, max_steps=10,
                    action="discrete", goal="area1", statuses=seen)
    assert seen


def test_every_member_of_64_is_the_single_gym_env_from_its_own_wide_start():
    """Wide shell starts (each member its own seed stream), pixel noise, random twists, the
    normalised observation and Eq 18: 64 members, 25 steps, autoresets on the way."""
    ends = _compare_random(WIDE, ["disturbances.noise_sigma_px=5.0", "controller.lost_target_iterations=3"],
                           64, 25, observation="normalised", reward="eq18",
                           mode=AutoresetMode.NEXT_STEP, max_steps=10)
    assert ends >= 64


def test_goal_observation_and_goal_rewards_match_the_single_encoders():
    """The batched "goal" dict and "sparse" reward, and "grid", on one member each."""
    _compare_random(WIDE, ["controller.lost_target_iterations=3"], 2, 12, observation="goal",
                    reward="sparse", mode=AutoresetMode.SAME_STEP, max_steps=6)
    _compare_random(WIDE, ["controller.lost_target_iterations=3"], 2, 12, observation="grid",
                    reward="distance", mode=AutoresetMode.NEXT_STEP, max_steps=6)


def test_same_step_autoreset_reports_the_final_observation():
    venv = VectorServoEnv(WIDE, 4, ["controller.lost_target_iterations=3"], action="twist",
                          observation="normalised", max_steps=3, autoreset_mode="SameStep")
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    venv.reset(seed=1)
    for _ in range(3):
        obs, r, term, trunc, info = venv.step(np.zeros((4, 6)))
    assert trunc.all() and info["_final_obs"].all()
    assert all(o.shape == venv.single_observation_space.shape for o in info["final_obs"])
    assert (venv.servo.iteration == 1).all()  # already restarted


# -- batched IBVS and PBVS -----------------------------------------------------------------------

def _single_ibvs_runs(cfg, src, seeds):
    env = ServoEnv(cfg, src)
    controller = registry.build(cfg, env.controller_context()).controller
    runs = []
    for s in seeds:
        step = env.reset(seed=s)
        rows = [step]
        while not step.last:
            step = env.step(controller.compute(step.features).twist)
            rows.append(step)
        runs.append(rows)
    env.close()
    return runs


@pytest.mark.parametrize("n_envs", [1, 64])
def test_batched_ibvs_follows_the_single_ibvs_controller(n_envs):
    """Wide starts, noise 5 px, the calibration error: batched IBVS (solver "normal") and the
    registry's IBVS on ServoEnv give the same trajectories to 1e-9, statuses and Eq 18 rewards
    included, to convergence or the 40-iteration budget."""
    cfg, src = load_task(WIDE, ["disturbances.noise_sigma_px=5.0", "controller.tolerance_px=20.0",
                                "disturbances.calibration=[1.05, 0.95, 1.1, 0.9]",
                                "controller.max_iterations=40", 'run.rerun="off"'])
    seeds = list(range(10, 10 + n_envs))
    runs = _single_ibvs_runs(cfg, src, seeds)
    servo = BatchServo(cfg, n_envs, src)
    ibvs = BatchIBVS(cfg.ibvs, servo.intrinsics_ctrl, servo.uv_desired, servo.Z_desired)
    servo.reset(seeds=seeds)
    k = 0
    while not servo.done.all():
        for i, rows in enumerate(runs):
            if k < len(rows):
                st = rows[k]
                _same(servo.camera_pose()[i], st.camera_pose, f"pose {i} {k}")
                _same(servo.uv[i], st.features.uv, f"pixels {i} {k}")
                _same(servo.reward[i], st.reward, f"reward {i} {k}")
                _same(servo.error_norm[i], st.error_norm, f"error norm {i} {k}")
                assert servo.status_names()[i] == st.status, (i, k)
        run = np.flatnonzero(~servo.done)
        servo.step(ibvs.compute(servo.uv[run], servo.visible[run], servo.depth[run]).twist, run)
        k += 1
    assert [len(r) for r in runs] == (servo.iteration).tolist()
    statuses = {r[-1].status for r in runs}
    assert "converged" in statuses


def test_run_controller_ends_episodes_as_run_episode():
    from vsrl.servo.episode import run_episode

    cfg, src = load_task(WIDE, ["controller.max_iterations=60", "controller.tolerance_px=5.0",
                                'run.rerun="off"'])
    seeds = [1, 2, 3, 4, 5]
    servo = BatchServo(cfg, len(seeds), src)
    ibvs = BatchIBVS(cfg.ibvs, servo.intrinsics_ctrl, servo.uv_desired, servo.Z_desired)
    res = run_controller(servo, lambda s, m: ibvs.compute(s.uv[m], s.visible[m], s.depth[m]), seeds=seeds)
    env = ServoEnv(cfg, src)
    controller = registry.build(cfg, env.controller_context()).controller
    for i, s in enumerate(seeds):
        ep = run_episode(env, controller, seed=s)
        assert (res.status[i], res.iterations[i]) == (ep.status, ep.iterations)
    env.close()


def _random_observations(rng, n_obs, uv_d, drop=True):
    uv = uv_d[None] + rng.normal(scale=80.0, size=(n_obs, len(uv_d), 2))
    visible = rng.random((n_obs, len(uv_d))) > (0.2 if drop else 0.0)
    uv[~visible] = np.nan
    depth = rng.uniform(0.3, 1.0, size=(n_obs, len(uv_d)))
    return uv, visible, depth


@pytest.mark.parametrize("settings", [
    dict(), dict(interaction="mean"), dict(interaction="desired"), dict(translation_only=True),
    dict(adaptive=(0.4, 0.05, 0.01)), dict(adaptive=(0.4, 0.05, 30.0, "visp")),
    dict(lam=0.9, max_linear=0.01)])
@pytest.mark.parametrize("solver", ["normal", "svd"])
def test_batched_ibvs_law_is_the_single_one(settings, solver):
    from vsrl.vision.camera import Intrinsics

    K = Intrinsics(579.4, 579.4, 319.5, 239.5, 640, 480).with_errors(1.05, 0.95, 1.1, 0.9)
    uv_d = np.array([[200.0, 120.0], [440.0, 120.0], [440.0, 360.0], [200.0, 360.0]])
    Z_d = np.full(4, 0.5)
    cfg = IBVSConfig(**settings)
    uv, visible, depth = _random_observations(np.random.default_rng(3), 300, uv_d)
    out = batch_ibvs(uv, visible, depth, uv_d, Z_d, K, cfg, solver=solver)
    single = IBVS(cfg, K, uv_d, Z_d)
    for k in range(len(uv)):
        ref = single.compute(ServoObservation(uv[k], visible[k], depth[k]))
        assert out.valid[k] == ref.valid
        assert np.allclose(out.twist[k], ref.twist, rtol=1e-9, atol=1e-12), (k, out.twist[k], ref.twist)


def test_batched_pbvs_law_is_the_single_one_on_the_true_pose():
    from vsrl.control.ibvs import saturate
    from vsrl.sim import poses
    from vsrl.vision.batch_camera import exact_features
    from vsrl.vision.camera import Intrinsics

    K = Intrinsics(579.4, 579.4, 319.5, 239.5, 640, 480)
    points_o = np.array([[0.7, -0.7, 0.5], [0.9, -0.7, 0.5], [0.9, -0.5, 0.5], [0.7, -0.5, 0.5]])
    desired = poses.pose_from_xyz_rpy([0.8, -0.6, 0.0], [0, 0, 0])
    uv_d = exact_features(desired[None, :3, :3], desired[None, :3, 3], points_o, K)[0][0]
    rng = np.random.default_rng(5)
    starts = [poses.pose_from_xyz_rpy(rng.normal([0.8, -0.6, -0.1], 0.1), rng.normal(0, 60, 3))
              for _ in range(100)]
    R = np.array([M[:3, :3] for M in starts])
    p = np.array([M[:3, 3] for M in starts])
    uv, visible, _ = _random_observations(rng, 100, uv_d)
    for cfg in (IBVSConfig(lam=0.2), IBVSConfig(lam=0.9, max_linear=0.02, max_angular=0.05),
                IBVSConfig(translation_only=True), IBVSConfig(adaptive=(0.5, 0.1, 0.01))):
        Re, te = pose_error_from_poses(R, p, desired, object_scale=0.7)
        out = batch_pbvs(Re, te, uv, visible, uv_d, cfg)
        single = PBVS(cfg, K, uv_d, points_o)
        for k in range(100):
            cdMc = poses.inverse(desired) @ starts[k]
            assert np.allclose(Re[k], cdMc[:3, :3], atol=1e-14) and np.allclose(te[k], 0.7 * cdMc[:3, 3], atol=1e-14)
            assert out.valid[k] == (visible[k].sum() >= 4)
            if not out.valid[k]:
                assert not out.twist[k].any()
                continue
            # PBVS.compute's law and saturation on the same pose error.
            lam = cfg.gain(float(np.linalg.norm(uv[k][visible[k]] - uv_d[visible[k]])))
            ref = single.twist(Re[k], te[k], lam)
            _, f = saturate(ref, cfg.max_linear, cfg.max_angular)
            if f < 1.0:
                ref = saturate(single.twist(Re[k], te[k], f * lam), cfg.max_linear, cfg.max_angular)[0]
            assert np.allclose(out.twist[k], ref, rtol=1e-10, atol=1e-13), (k, out.twist[k], ref)


# -- residual base and the SB3 adapter -----------------------------------------------------------

def test_ibvs_base_with_zero_correction_is_batched_ibvs():
    venv = VectorServoEnv(WIDE, 8, ["controller.max_iterations=30"], action="twist",
                          observation="normalised", reward="dense", base="ibvs", residual_scale=0.3)
    venv.reset(seed=3)
    servo = BatchServo(venv.config, 8, venv.source)
    ibvs = BatchIBVS(venv.config.ibvs, servo.intrinsics_ctrl, servo.uv_desired, servo.Z_desired)
    servo.max_iterations = venv.servo.max_iterations
    servo.reset(seeds=list(range(3, 11)))
    for _ in range(10):
        _, _, term, trunc, info = venv.step(np.zeros((8, 6)))
        assert info["base_valid"].all()
        servo.step(ibvs.compute(servo.uv, servo.visible, servo.depth).twist)
        _same(venv.camera_pose, servo.camera_pose(), "residual pose")


def test_sb3_adapter_runs_ppo():
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO

    from vsrl.rl.vector_sb3 import SB3VecEnv

    torch.set_num_threads(1)
    venv = SB3VecEnv(VectorServoEnv(WIDE, 16, ["controller.lost_target_iterations=3"], action="twist",
                                    observation="normalised", reward="dense", max_steps=20,
                                    autoreset_mode="SameStep"))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256


def test_gymnasium_vector_wrappers_and_partial_resets():
    import gymnasium as gym

    venv = VectorServoEnv(WIDE, 4, ["controller.lost_target_iterations=3"], action="twist",
                          observation="normalised", reward="dense", max_steps=4)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(gym.wrappers.vector.NormalizeObservation(venv))
    envs.reset(seed=0)
    episodes = 0
    for _ in range(10):
        obs, r, term, trunc, info = envs.step(np.zeros((4, 6)))
        assert obs.shape == (4, 20) and np.all(np.isfinite(obs))
        episodes += int(info.get("_episode", np.zeros(4, bool)).sum())
    assert episodes >= 4
    before = venv.camera_pose
    venv.reset(options={"reset_mask": np.array([True, False, False, True])})
    after = venv.camera_pose
    assert np.array_equal(before[1:3], after[1:3]) and not np.array_equal(before[0], after[0])
