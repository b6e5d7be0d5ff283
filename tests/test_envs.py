"""vsrl/Servo-v0 (vsrl.rl): Gymnasium's checker on every observation x action x reward,
vector environments, seeding, the goal "area1", and the shared encoders."""

import functools
import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vsrl.rl  # noqa: F401 - registers vsrl/Servo-v0
from vsrl.control import ServoObservation
from vsrl.rl import observation_encoding as observations, reward_shaping as rewards
from vsrl.rl.action_encoding import ActionMap
from vsrl.rl.gym_env import ServoGymEnv

TASK = "tasks/6_1_1_ideal_qlearning.toml"
FAST = ['scene.plant="free"', 'features.source="exact"']
#: A small image with 5 px cells keeps the 32 x 24 grid (and the areas) of 640 x 480.
SMALL_IMAGE = ['scene.width=160', 'scene.height=120', 'rl.cell_px=5']


def make(**kw):
    kw.setdefault("overrides", FAST)
    return gym.make("vsrl/Servo-v0", task=TASK, **kw)


@pytest.mark.parametrize("observation,action,reward",
                         [c for c in itertools.product(observations.OBSERVATIONS, ("discrete", "twist"),
                                                       rewards.REWARDS)
                          # "goal" pays only goal rewards (compute_reward must give its reward);
                          # the goal rewards on other observations once each, on "normalised".
                          if (c[0] == "goal") == (c[2] in rewards.GOAL_REWARDS)
                          or (c[0] == "normalised" and c[1] == "twist")])
def test_env_checker_passes(observation, action, reward):
    overrides = FAST + (SMALL_IMAGE if observation == "image" else [])
    env = make(overrides=overrides, observation=observation, action=action, reward=reward, max_steps=20)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_env_checker_with_goal_area1_and_rendered_pixels():
    env = make(overrides=['scene.plant="free"'] + SMALL_IMAGE, observation="grid", goal="area1",
               max_steps=10, render_mode="rgb_array")
    try:
        check_env(env.unwrapped)
        env.reset(seed=0)
        assert env.render().shape == (120, 160, 3)
    finally:
        env.close()


@pytest.mark.parametrize("vector", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_vector_envs_run_two_copies(vector):
    fn = functools.partial(ServoGymEnv, task=TASK, overrides=FAST, observation="features",
                           action="twist", max_steps=5)
    # Async: "spawn", as the module docstring says (a fork after the parent's dummy env made
    # an EGL context deadlocks in Mesa).
    envs = vector([fn, fn]) if vector is gym.vector.SyncVectorEnv else vector([fn, fn], context="spawn")
    try:
        envs.action_space.seed(0)
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 12) and obs.dtype == np.float32
        for _ in range(7):  # past the 5-step budget: autoreset
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
            assert obs.shape == (2, 12) and reward.shape == (2,) and np.all(np.isfinite(reward))
    finally:
        envs.close()


def _episode(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return out


def test_same_seed_same_episode():
    env = make(overrides=FAST + ["disturbances.noise_sigma_px=5"], observation="features",
               action="twist", reward="dense", max_steps=30)
    try:
        rng = np.random.default_rng(0)
        actions = rng.uniform(-0.05, 0.05, size=(25, 6)).astype(np.float32)
        a, b, c = _episode(env, 3, actions), _episode(env, 3, actions), _episode(env, 4, actions)
        assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
        assert not all(np.array_equal(x, y) for x, y in zip(a, c))  # the noise follows the seed
    finally:
        env.close()


def test_goal_area1_terminates_when_the_tracked_cell_enters_area1():
    env = make(observation="grid", action="discrete", reward="eq18", goal="area1", max_steps=60)
    try:
        obs, _ = env.reset(seed=0)
        servo = env.unwrapped.servo
        c0, r0, c1, r1 = servo.area1.bounds
        for _ in range(60):
            col, row = round(obs[0] * (servo.grid.ncols - 1)), round(obs[1] * (servo.grid.nrows - 1))
            # The free camera at Table 1: -wx moves the point up the image, +wy to the left.
            action = 1 if row > r1 else 2
            obs, r, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        assert terminated and info["is_success"] and info["status"] == "goal" and r == 100.0
        assert c0 <= col <= c1 + 1 and r0 <= row <= r1 + 1
    finally:
        env.close()


def test_truncated_on_the_step_budget_with_a_measured_last_observation():
    env = make(observation="features", action="twist", max_steps=3)
    try:
        env.reset(seed=0)
        for k in range(3):
            obs, _, terminated, truncated, info = env.step(np.zeros(6, np.float32))
        assert truncated and not terminated and info["status"] == "running"
        assert obs.reshape(4, 3)[:, 2].tolist() == [1, 1, 1, 1]  # all points still measured
    finally:
        env.close()


def test_features_and_grid_encoders():
    uv_d = np.array([[100.0, 100.0], [200.0, 100.0], [200.0, 200.0], [100.0, 200.0]])
    from vsrl.control import Grid

    grid = Grid(640, 480, 20)
    obs = ServoObservation(uv=np.array([[np.nan, np.nan], [264.0, 148.0], [264.0, 248.0], [164.0, 248.0]]),
                           visible=[False, True, True, True], depth=np.ones(4))
    f = observations.encode_features(obs, uv_d, (640, 480)).reshape(4, 3)
    assert f[0].tolist() == [0, 0, 0]
    np.testing.assert_allclose(f[1], [64 / 640, 48 / 480, 1.0], rtol=1e-6)
    # Point 0 is out of view: its cell is estimated from the others' shift (64, 48) px.
    g = observations.encode_grid(obs, uv_d, grid, 0)
    np.testing.assert_allclose(g, [(164 // 20) / 31, (148 // 20) / 23, 0.0], rtol=1e-6)
    none = ServoObservation(uv=np.full((4, 2), np.nan), visible=[False] * 4, depth=np.ones(4))
    assert observations.encode_grid(none, uv_d, grid, 0).tolist() == [0, 0, 0]


def test_rewards_and_twist_actions():
    assert rewards.eq18(math.nan) == -30.0 and rewards.eq18(30.0) == 30.0
    uv_d = np.zeros((4, 2))
    far = ServoObservation(uv=np.full((4, 2), 20.0), visible=[True] * 4, depth=np.ones(4))
    near = ServoObservation(uv=np.full((4, 2), 10.0), visible=[True, True, True, False], depth=np.ones(4))
    # |e| over the 3 points seen in both: 20 sqrt(6) -> 10 sqrt(6); one point lost costs 1.
    assert rewards.dense(far, near, uv_d) == pytest.approx(10 * math.sqrt(6) / 10 - 1.0)
    from vsrl.servo.config import load_text

    amap = ActionMap.from_config("twist", load_text(""))
    t = amap.twist(np.ones(6))
    assert np.linalg.norm(t[:3]) <= amap.max_linear + 1e-12
    assert np.linalg.norm(t[3:]) <= amap.max_angular + 1e-12
    np.testing.assert_allclose(amap.twist(np.array([0.1, 0, 0, 0, 0, 0])), [0.025, 0, 0, 0, 0, 0])


def test_bad_keyword_and_bad_override_are_refused():
    from vsrl.servo.config import ConfigError

    with pytest.raises(ValueError, match="observation must be one of"):
        make(observation="pixels")
    with pytest.raises(ConfigError, match="no_such_key"):
        make(overrides=["scene.no_such_key=1"])
