"""``vsrl/Servo-v0``: one task file's servo (``vsrl.servo.env.ServoEnv``) as a Gymnasium environment.

The same scene, feature pipeline, disturbances, goal s* and termination as ``vsrl.run``; what
the agent sees, does and is paid is chosen by keyword:

* ``observation``: "features" | "grid" | "image" | "normalised" (every entry in [-1, 1]: errors,
  image positions and visibility of the points) | "goal" (a Dict for HER: the "normalised"
  vector, achieved_goal = the measured s, desired_goal = s*) (``vsrl.rl.observation_encoding``);
* ``action``: "discrete" (the paper's four NN-RL actions) | "twist" (Box(6) in [-1, 1] scaled
  and saturated like IBVS's twist) (``vsrl.rl.action_encoding``);
* ``reward``: "eq18" | "dense" | "sparse" | "distance" (``vsrl.rl.reward_shaping``; the last two
  are functions of the goals, and ``compute_reward(achieved_goal, desired_goal, info)`` gives
  them vectorised, as HER relabels; observation "goal" needs one of them);
* ``goal``: "converge" (the task's own end: every point visible and the error norm under
  ``controller.tolerance_px``) | "area1" (the tracked feature's measured cell inside area 1,
  the paper's step 1 - what the discrete actions alone can reach).

``terminated``: the goal is reached, or the servo fails (target lost, or a plant fault:
singularity / joint-limit halt, invalid command, physics error; ``ServoStep.status``);
``truncated``: ``max_steps`` steps (default ``controller.max_iterations``) without either.
The last observation of a truncated episode is a real measurement (the inner budget is set one
past ours), so a learner can bootstrap from it. ``reset(seed=...)`` re-seeds the servo's pixel
noise (``ServoEnv.reset(seed)``) and Gymnasium's ``np_random``. ``info``: status (the servo's,
or "goal" for area 1), iteration, error_norm [px] (inf unless every point is visible),
is_success.

The registered ids (``vsrl.rl``): ``vsrl/Servo-v0`` takes every keyword; ``vsrl/ServoTable1-v0``,
``vsrl/ServoTable2-v0`` and ``vsrl/ServoFreeCamera-v0`` fix a task and its settings
(``preset_overrides``, applied before ``overrides``) and defaults for the rest (docs/environments.md).

Vector environments: ``gymnasium.vector.SyncVectorEnv`` as usual; ``AsyncVectorEnv`` with
``context="spawn"`` (or "forkserver") and picklable env factories, e.g.
``functools.partial(ServoGymEnv, task=..., ...)``: AsyncVectorEnv builds a dummy environment in
the parent, whose EGL context (the goal image is always rendered) makes a forked worker
deadlock in Mesa.

One step is one control iteration (``scene.control_dt``, 1 s on the paper's clock). The
environment records nothing: ``run.rerun`` is forced "off" (images are rendered only for the
"image" observation, ``render()`` or rendered features).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from vsrl.servo.config import ConfigError, TaskConfig, load_text
from vsrl.servo.env import CONVERGED, PLANT_FAULTS, STALE_MEASUREMENTS, TARGET_LOST, ServoEnv, ServoStep

from . import observation_encoding as obs_enc
from . import reward_shaping as rewards
from .action_encoding import ACTIONS, ActionMap

REPO_ROOT = Path(__file__).resolve().parents[2]
GOALS = ("converge", "area1")


def resolve_task(task: str | Path) -> Path:
    """A task file: as given (relative to the working folder), else relative to the repository."""
    path = Path(task)
    if path.is_file() or path.is_absolute():
        return path
    return REPO_ROOT / path if (REPO_ROOT / path).is_file() else path


def load_task(task: str | Path, overrides=()) -> tuple[TaskConfig, str]:
    """(config, source) of a task file with ``--set``-style overrides ("key=value" strings);
    ConfigError naming the file for a missing or invalid one."""
    path = resolve_task(task)
    if not path.is_file():
        from vsrl.servo.task_files import did_you_mean

        raise ConfigError("task config not found" + did_you_mean(task), str(task))
    return load_text(path.read_text(), str(path), list(overrides)), str(path)


def _choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return value


class ServoGymEnv(gym.Env):
    """The servo of one task as a Gymnasium environment (module docstring).

    Args:
        task: task file (TOML), e.g. "tasks/6_1_1_ideal_qlearning.toml".
        overrides: "section.key=value" strings, as ``vsrl.run --set``.
        preset_overrides: the same, applied first (a registered id's own settings, so a
            user's ``overrides`` add to them rather than replace them).
        observation, action, reward, goal: the keywords of the module docstring.
        max_steps: step budget of an episode (default ``controller.max_iterations``).
        render_mode: None or "rgb_array" (the wrist camera's image, (H, W, 3) uint8).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, task: str | Path, overrides=(), observation: str = "features",
                 action: str = "discrete", reward: str = "eq18", goal: str = "converge",
                 max_steps: int | None = None, render_mode: str | None = None,
                 preset_overrides=()):
        self.observation_kind = _choice("observation", observation, obs_enc.OBSERVATIONS)
        self.action_kind = _choice("action", action, ACTIONS)
        self.reward_kind = _choice("reward", reward, rewards.REWARDS)
        self.goal = _choice("goal", goal, GOALS)
        goal_reward = reward in rewards.GOAL_REWARDS
        if observation == "goal" and not goal_reward:
            raise ValueError(f'observation "goal" needs reward "sparse" or "distance" (the ones '
                             f"compute_reward gives); got {reward!r}")
        if goal_reward and goal != "converge":
            raise ValueError(f'reward {reward!r} pays for reaching s*: it needs goal "converge"')
        if render_mode is not None:
            _choice("render_mode", render_mode, tuple(self.metadata["render_modes"]))
        self.render_mode = render_mode
        cfg, source = load_task(task, [*preset_overrides, *overrides, 'run.rerun="off"'])
        self.config, self.source = cfg, source
        self.max_steps = int(cfg.controller.max_iterations if max_steps is None else max_steps)
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
        self.servo = ServoEnv(cfg, source)
        if reward == "eq18" or goal == "area1":
            # They use area 1: checked here too when the task's own controller has no areas.
            self.servo.check_areas()
        # One past our budget: the observation that truncates is still measured.
        self.servo.max_iterations = self.max_steps + 1
        if observation == "image" or render_mode == "rgb_array":
            self.servo.task.render_images = True
        self.actions = ActionMap.from_config(action, cfg)
        self.action_space = self.actions.space
        s = cfg.scene
        self.observation_space = obs_enc.space(observation, len(self.servo.uv_desired), s.width,
                                               s.height, s.greyscale)
        self._uv_desired = np.asarray(self.servo.uv_desired, dtype=float)
        self._image_size = (s.width, s.height)
        self._tolerance_px = float(cfg.controller.tolerance_px)
        self._last: ServoStep | None = None
        self._steps = 0

    # -- encoding ----------------------------------------------------------------------------
    def _encode(self, step: ServoStep):
        return obs_enc.encode(self.observation_kind, step.features, step.image, self._uv_desired,
                              self.servo.grid, self.servo.tracked_index)

    def _in_area1(self, step: ServoStep) -> bool:
        i = self.servo.tracked_index
        if not step.features.visible[i]:
            return False
        u, v = step.features.uv[i]
        return self.servo.area1.contains(self.servo.grid.cell_of(float(u), float(v)))

    def _info(self, step: ServoStep, goal: bool) -> dict:
        return {"status": "goal" if goal and self.goal == "area1" else step.status,
                "iteration": step.iteration,
                # inf, not NaN, when a point is out of view: NaN != NaN would make two equal
                # infos differ (Gymnasium's determinism checks compare them).
                "error_norm": float(step.error_norm) if np.isfinite(step.error_norm) else np.inf,
                "is_success": bool(goal)}

    # -- gymnasium API -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._last = self.servo.reset(seed=seed)
        self._steps = 0
        return self._encode(self._last), self._info(self._last, False)

    def step(self, action):
        if self._last is None:
            raise RuntimeError("call reset() before step()")
        before = self._last
        now = self.servo.step(self.actions.twist(action))
        self._last = now
        self._steps += 1
        goal = now.status == CONVERGED if self.goal == "converge" else self._in_area1(now)
        failed = now.status in (TARGET_LOST, STALE_MEASUREMENTS) or now.status in PLANT_FAULTS
        # The servo may end on convergence under goal "area1" too: it cannot step further.
        terminated = goal or failed or now.status == CONVERGED
        truncated = not terminated and self._steps >= self.max_steps
        obs = self._encode(now)
        if self.reward_kind == "eq18":
            r = rewards.eq18(now.reward)
        elif self.reward_kind in rewards.GOAL_REWARDS:
            goals = obs if self.observation_kind == "goal" else obs_enc.encode_goal(
                now.features, self._uv_desired, self._image_size)
            r = float(self.compute_reward(goals["achieved_goal"], goals["desired_goal"], {}))
        else:
            r = rewards.dense(before.features, now.features, self._uv_desired, goal, failed)
        return obs, r, terminated, truncated, self._info(now, goal)

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """The reward of goal vectors (..., 2N) (``reward`` "sparse" or "distance"), vectorised
        over the leading axes: (...,) float32, the env's own reward for a step whose measured
        features are ``achieved_goal`` when the goal is ``desired_goal`` (HER relabels with it;
        ``info`` is unused)."""
        if self.reward_kind not in rewards.GOAL_REWARDS:
            raise ValueError(f"compute_reward needs reward 'sparse' or 'distance', not {self.reward_kind!r}")
        return rewards.goal_reward(self.reward_kind, achieved_goal, desired_goal, self._image_size,
                                   self._tolerance_px)

    def render(self):
        if self.render_mode != "rgb_array" or self._last is None:
            return None
        image = np.asarray(self._last.image, dtype=np.uint8)
        return np.repeat(image[:, :, None], 3, axis=2) if image.ndim == 2 else image

    def close(self):
        self.servo.close()
