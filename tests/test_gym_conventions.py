"""Gymnasium conventions of issue 24 point 2: the ready-made ids (with max_episode_steps), the
normalised and goal-conditioned observations, compute_reward for HER, timeouts as truncated,
and the arm's safe envelope in the environment."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vsrl.rl
from vsrl.control import ServoObservation
from vsrl.rl import observation_encoding as observations
from vsrl.rl import reward_shaping as rewards
from vsrl.servo.config import ConfigError, load_text
from vsrl.servo.env import PLANT_FAULTS

READY = (vsrl.rl.TABLE1_ID, vsrl.rl.TABLE2_ID, vsrl.rl.FREE_CAMERA_ID)


@pytest.mark.parametrize("env_id", READY)
def test_ready_made_ids_make_without_keywords_and_pass_the_checker(env_id):
    spec = gym.spec(env_id)
    assert spec.max_episode_steps == vsrl.rl.EPISODE_STEPS[env_id] > 0
    env = gym.make(env_id)
    try:
        inner = env.unwrapped
        assert inner.max_steps == spec.max_episode_steps
        assert (inner.observation_kind, inner.action_kind) == ("normalised", "twist")
        assert inner.config.features.source == "exact"
        assert inner.config.scene.twist_envelope == "scale"
        check_env(inner, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
    finally:
        env.close()
    assert gym.spec(vsrl.rl.ENV_ID).max_episode_steps is None  # the task's own budget


def test_user_overrides_add_to_the_ids_settings():
    env = gym.make(vsrl.rl.TABLE1_ID, overrides=["disturbances.noise_sigma_px=0"])
    try:
        cfg = env.unwrapped.config
        assert cfg.disturbances.noise_sigma_px == 0 and cfg.scene.twist_envelope == "scale"
    finally:
        env.close()


def test_registration_survives_without_gymnasium():
    code = textwrap.dedent("""
        import importlib.abc, sys
        class NoGym(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name.split(".")[0] == "gymnasium":
                    raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        sys.meta_path.insert(0, NoGym())
        import vsrl.rl
        print(vsrl.rl.ENV_ID, vsrl.rl.EPISODE_STEPS[vsrl.rl.TABLE1_ID])
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["vsrl/Servo-v0", str(vsrl.rl.EPISODE_STEPS[vsrl.rl.TABLE1_ID])]


def test_timeouts_are_truncated_not_terminated():
    env = gym.make(vsrl.rl.FREE_CAMERA_ID, max_steps=4, max_episode_steps=4)
    try:
        env.reset(seed=0)
        for _ in range(4):
            obs, _, terminated, truncated, info = env.step(np.zeros(6, np.float32))
        assert truncated and not terminated and info["status"] == "running"
        assert obs.reshape(4, 5)[:, 4].tolist() == [1, 1, 1, 1]  # a measured last observation
    finally:
        env.close()


def _obs(uv, visible):
    return ServoObservation(uv=np.array(uv, float), visible=visible, depth=np.ones(len(visible)))


def test_normalised_encoding_is_bounded_and_keeps_the_features_entries():
    rng = np.random.default_rng(0)
    uv_d = np.array([[100.0, 100.0], [500.0, 100.0], [500.0, 400.0], [100.0, 400.0]])
    space = observations.space("normalised", 4, 640, 480, False)
    for _ in range(50):
        uv = rng.uniform(-0.5, 640, size=(4, 2)) * [1, 0.75]
        visible = rng.random(4) < 0.7
        uv[~visible] = np.nan
        obs = _obs(uv, visible)
        x = observations.encode_normalised(obs, uv_d, (640, 480))
        assert space.contains(x) and np.all(np.abs(x) <= 1.0)
        f = observations.encode_features(obs, uv_d, (640, 480)).reshape(4, 3)
        x = x.reshape(4, 5)
        np.testing.assert_array_equal(x[:, [0, 1, 4]], f)  # error and flag as "features"
    # The image centre at 0, the borders at +-1.
    corner = observations.encode_normalised(_obs([[319.5, 239.5], [-0.5, -0.5], [639.5, 479.5],
                                                  [0, 0]], [True, True, True, False]), uv_d, (640, 480))
    np.testing.assert_allclose(corner.reshape(4, 5)[:3, 2:4], [[0, 0], [-1, -1], [1, 1]])
    assert corner.reshape(4, 5)[3].tolist() == [0] * 5


def test_existing_encodings_are_unchanged():
    """The shipped policies' encodings: "features" is the error over (W, H) and the flag."""
    uv_d = np.array([[100.0, 100.0], [200.0, 100.0]])
    obs = _obs([[164.0, 148.0], [np.nan, np.nan]], [True, False])
    f = observations.encode("features", obs, None, uv_d, observations.Grid(640, 480, 20), 0)
    assert f.dtype == np.float32
    assert f.tobytes() == np.array([64 / 640, 48 / 480, 1, 0, 0, 0], np.float32).tobytes()


def test_goal_observation_and_vectorised_compute_reward_match_the_step_reward():
    for reward in rewards.GOAL_REWARDS:
        env = gym.make(vsrl.rl.FREE_CAMERA_ID, observation="goal", reward=reward, max_steps=30,
                       max_episode_steps=30)
        try:
            inner = env.unwrapped
            check_env(inner, skip_render_check=True)
            obs, _ = env.reset(seed=2)
            achieved, desired, paid = [], [], []
            rng = np.random.default_rng(0)
            for _ in range(10):
                obs, r, terminated, truncated, info = env.step(rng.uniform(-0.1, 0.1, 6).astype(np.float32))
                achieved.append(obs["achieved_goal"]), desired.append(obs["desired_goal"]), paid.append(r)
                if terminated or truncated:
                    break
            batch = inner.compute_reward(np.array(achieved), np.array(desired), [{}] * len(paid))
            assert batch.shape == (len(paid),)
            np.testing.assert_array_equal(batch, np.array(paid, np.float32))
            # The goal itself pays the most: 0.
            assert np.all(inner.compute_reward(np.array(desired), np.array(desired), None) == 0)
            if reward == "sparse":
                assert set(batch.tolist()) <= {0.0, -1.0}
            else:
                assert np.all(batch <= 0)
        finally:
            env.close()
    with pytest.raises(ValueError, match="goal"):
        gym.make(vsrl.rl.FREE_CAMERA_ID, observation="goal", reward="dense")


def test_sparse_reward_is_the_convergence_tolerance():
    uv_d = np.array([[100.0, 100.0], [200.0, 100.0]])
    d = observations.goal_position(uv_d, (640, 480))
    near = observations.goal_position(uv_d + [[0.5, 0.0], [0.0, 0.5]], (640, 480))
    far = observations.goal_position(uv_d + [[3.0, 0.0], [0.0, 0.0]], (640, 480))
    px = observations.goal_pixel_distance(np.stack([near, far]), np.stack([d, d]), (640, 480))
    np.testing.assert_allclose(px, [np.sqrt(0.5), 3.0], atol=1e-4)  # float32 goals: ~1e-5 px
    r = rewards.goal_reward("sparse", np.stack([near, far]), np.stack([d, d]), (640, 480), 1.0)
    assert r.tolist() == [0.0, -1.0]


def test_her_with_sac_runs_a_few_hundred_steps():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3 import HerReplayBuffer, SAC

    env = gym.make(vsrl.rl.FREE_CAMERA_ID, observation="goal", reward="sparse", max_steps=25,
                   max_episode_steps=25)
    try:
        model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                    replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                    learning_starts=100, batch_size=32, train_freq=25, gradient_steps=2, buffer_size=1000,
                    policy_kwargs={"net_arch": [32, 32]}, seed=0, verbose=0, device="cpu")
        model.learn(total_timesteps=250)  # 10 episodes of 25 steps: HER relabels and trains
        assert model.num_timesteps >= 250 and model.replay_buffer.size() > 0
        obs, _ = env.reset(seed=0)
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(action)
    finally:
        env.close()
    assert sb3  # imported


def test_twist_envelope_key_is_validated_and_reaches_the_plant():
    with pytest.raises(ConfigError, match="twist_envelope"):
        load_text('[scene]\ntwist_envelope = "slow"\n', "x.toml")
    assert load_text("").scene.twist_envelope == "halt"
    env = gym.make(vsrl.rl.TABLE1_ID)
    try:
        assert env.unwrapped.servo.task.plant.mapping.envelope == "scale"
    finally:
        env.close()
    env = gym.make(vsrl.rl.ENV_ID, task="tasks/table1_near.toml")
    try:
        assert env.unwrapped.servo.task.plant.mapping.envelope == "halt"
    finally:
        env.close()


def test_random_twists_on_the_ur5_end_in_no_plant_fault_with_the_envelope():
    """The issue's random-action experiment in small: uniform actions in [-1, 1]^6 on the UR5
    from the Table 1 starts; with the envelope no episode ends in a halt."""
    env = gym.make(vsrl.rl.TABLE1_ID, max_steps=60, max_episode_steps=60)
    try:
        for seed in range(3):
            env.reset(seed=seed)
            rng = np.random.default_rng(seed)
            while True:
                _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
                assert info["status"] not in PLANT_FAULTS
                if terminated or truncated:
                    break
    finally:
        env.close()


def test_random_actions_bench_runs_and_reports():
    from vsrl.bench.random_actions import report, run_mode

    halt = run_mode("tasks/6_1_1_ideal_qlearning.toml", (), "halt", 2, 20)
    scale = run_mode("tasks/6_1_1_ideal_qlearning.toml", (), "scale", 2, 20)
    assert len(halt.statuses) == len(scale.statuses) == 2
    assert not any(s in PLANT_FAULTS for s in scale.statuses)
    assert all(1 <= n <= 20 for n in halt.lengths + scale.lengths)
    text = report([halt, scale], 2, 20, "python -m vsrl.bench random-actions --seeds 2")
    assert "| `6_1_1_ideal_qlearning` | task's | scale |" in text and "commit" in text
