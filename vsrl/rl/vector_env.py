"""N free-camera servo tasks as one ``gymnasium.vector.VectorEnv``, stepped on numpy arrays.

``VectorServoEnv(task, num_envs, ...)`` is N copies of ``vsrl.rl.gym_env.ServoGymEnv`` on the same
task, stepped as one batch (``vsrl.rl.vector_servo.BatchServo``: SE(3) exponential map, exact
projection, field-of-view test, pixel noise, Eq 18, termination; no Python loop over members in
a step), for the configs the batch reproduces exactly (``check_batchable``: ``scene.plant =
"free"``, ``features.source = "exact"``, no latency, drops, filter, occluder or lens; anything
else is a ConfigError naming the key). Member i is the single environment reset with seed
``seed + i`` (``reset(seed=seed)``; the first reset without a seed uses ``run.seed + i``), then
autoreset without a seed (its streams go on), as ServoGymEnv is reset by a training loop:
pixel noise from child 0 of ``SeedSequence(seed)``, starts drawn from the task's ``[start]``
distribution on child 4 (tests/test_vector_env.py checks trajectories to 1e-9).

Keywords as ServoGymEnv's (the same defaults, the same meaning):

* ``observation``: "features" | "normalised" | "grid" | "goal" (a Dict, for HER); not "image";
* ``action``: "discrete" | "twist" (``vsrl.rl.action_encoding.ActionMap``, saturated like IBVS);
* ``reward``: "eq18" | "dense" | "sparse" | "distance"; ``goal``: "converge" | "area1";
* ``max_steps``: the step budget (default ``controller.max_iterations``), ``truncated`` past it.

Batch-only keywords:

* ``autoreset_mode``: ``gymnasium.vector.AutoresetMode.NEXT_STEP`` (default, Gymnasium's own: the
  step after an episode's end resets that member, ignores its action and returns its first
  observation with reward 0) or ``SAME_STEP`` (the member is reset in the step that ends its
  episode; the last observation is in ``info["final_obs"]``, its info in ``info["final_info"]``,
  as ``SyncVectorEnv`` does). ``metadata["autoreset_mode"]`` says which.
* ``base``: None, or "ibvs": residual control - the twist applied is IBVS's (batched Eq 5,
  ``vsrl.control.batch_ibvs``, with the task's [ibvs] settings) plus the action's twist times
  ``residual_scale`` (action "twist" only), then saturated. ``info["base_valid"]`` says where
  IBVS had a command (zero twist elsewhere, so the correction alone acts). Depth mode "pnp" is
  not batched: IBVS needs ``depth.mode`` "true" or "constant" (or ``ibvs.interaction =
  "desired"``).

``info`` (arrays over members, each with its ``_key`` mask): status, iteration, error_norm
(inf unless every point is visible), is_success, as ServoGymEnv's. ``camera_pose`` (N, 4, 4):
the members' oMc now.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from vsrl.control.batch_ibvs import BatchIBVS, saturate
from vsrl.servo.config import TaskConfig

from . import observation_encoding as obs_enc
from . import reward_shaping as rewards
from .action_encoding import ACTIONS, ActionMap
from .gym_env import GOALS, load_task
from .vector_servo import (CONVERGED, INVALID_COMMAND, RUNNING, STATUS_NAMES, TARGET_LOST,
                           BatchServo)

OBSERVATIONS = ("features", "normalised", "grid", "goal")
BASES = (None, "ibvs")


def _clip1(x: np.ndarray) -> np.ndarray:
    """``np.clip(x, -1, 1)`` (NaN kept) without np.clip's Python wrapper."""
    return np.minimum(np.maximum(x, -1.0), 1.0)


def _choice(name: str, value, allowed: tuple) -> object:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(str, allowed))}; got {value!r}")
    return value


class VectorServoEnv(gym.vector.VectorEnv):
    """N free-camera servo tasks of one task file (module docstring).

    Args:
        task: task file (TOML), or a validated ``TaskConfig`` (then ``source`` names it).
        num_envs: N.
        overrides, preset_overrides: "section.key=value" strings, as ServoGymEnv's.
        observation, action, reward, goal, max_steps: as ServoGymEnv's.
        autoreset_mode, base, residual_scale: module docstring.
        solver: IBVS's least-squares solver for ``base = "ibvs"`` ("normal" or "svd",
            ``vsrl.control.batch_ibvs``).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, task: str | Path | TaskConfig, num_envs: int, overrides=(),
                 observation: str = "features", action: str = "discrete", reward: str = "eq18",
                 goal: str = "converge", max_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 base: str | None = None, residual_scale: float = 0.2, preset_overrides=(),
                 source: str = "<config>", solver: str = "normal"):
        self.observation_kind = _choice("observation", observation, OBSERVATIONS)
        self.action_kind = _choice("action", action, ACTIONS)
        self.reward_kind = _choice("reward", reward, rewards.REWARDS)
        self.goal = _choice("goal", goal, GOALS)
        self.base = _choice("base", base, BASES)
        goal_reward = reward in rewards.GOAL_REWARDS
        if observation == "goal" and not goal_reward:
            raise ValueError(f'observation "goal" needs reward "sparse" or "distance"; got {reward!r}')
        if goal_reward and goal != "converge":
            raise ValueError(f'reward {reward!r} pays for reaching s*: it needs goal "converge"')
        mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP")
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        if isinstance(task, TaskConfig):
            cfg = task
            if overrides or preset_overrides:
                raise ValueError("overrides apply to a task file; pass them to load_task with a config")
        else:
            cfg, source = load_task(task, [*preset_overrides, *overrides, 'run.rerun="off"'])
        self.config, self.source = cfg, source
        self.max_steps = int(cfg.controller.max_iterations if max_steps is None else max_steps)
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
        self.servo = BatchServo(cfg, num_envs, source)
        # One past our budget, as ServoGymEnv: the observation that truncates is still measured.
        self.servo.max_iterations = self.max_steps + 1
        self.servo.eq18 = reward == "eq18"  # Eq 18 is paid by reward "eq18" alone
        self.num_envs = N = self.servo.num_envs
        self.actions = ActionMap.from_config(action, cfg)
        self.single_action_space = self.actions.space
        self.action_space = batch_space(self.single_action_space, N)
        s = cfg.scene
        self.single_observation_space = obs_enc.space(observation, self.servo.n_points, s.width,
                                                      s.height, s.greyscale)
        self.observation_space = batch_space(self.single_observation_space, N)
        self._image_size = (s.width, s.height)
        self._scale = np.array(self._image_size, dtype=float)
        self._centre, self._half = obs_enc.image_centre_and_half(self._image_size)
        self._tolerance_px = float(cfg.controller.tolerance_px)
        if action == "discrete":
            self._table = np.array([self.actions.action_set.twist(i) for i in range(self.actions.action_set.n)])
        if base == "ibvs":
            if action != "twist":
                raise ValueError('base "ibvs" adds a correction to IBVS\'s twist: it needs action "twist"')
            if not (np.isfinite(residual_scale) and residual_scale >= 0):
                raise ValueError(f"residual_scale must be finite and >= 0, got {residual_scale!r}")
            if not self.servo.depth_available and cfg.ibvs.interaction != "desired":
                from vsrl.servo.config import ConfigError

                raise ConfigError('base "ibvs" needs depths: depth.mode "pnp" is not batched (use '
                                  '"true" or "constant", or ibvs.interaction = "desired")',
                                  source, "depth.mode", cfg.depth.mode)
            self.ibvs = BatchIBVS(cfg.ibvs, self.servo.intrinsics_ctrl, self.servo.uv_desired,
                                  self.servo.Z_desired, solver=solver)
        self.residual_scale = float(residual_scale)
        self._steps = np.zeros(N, dtype=np.int64)
        self._autoreset = np.zeros(N, dtype=bool)
        self._started = False
        self._base_valid = np.zeros(N, dtype=bool)

    # -- views -----------------------------------------------------------------------------------
    @property
    def camera_pose(self) -> np.ndarray:
        """(N, 4, 4) oMc of every member now."""
        return self.servo.camera_pose()

    # -- encodings (the batched forms of vsrl.rl.observation_encoding's) -------------------------
    def _encode(self, members=None):
        s = self.servo
        sel = slice(None) if members is None else members
        uv, vis = s.uv[sel], s.visible[sel]
        kind = self.observation_kind
        if kind == "features":
            return self._features(uv, vis)
        if kind == "normalised":
            return self._normalised(uv, vis)
        if kind == "grid":
            return self._grid(uv, vis)
        return {"observation": self._normalised(uv, vis), "achieved_goal": self._achieved(uv, vis),
                "desired_goal": np.broadcast_to(obs_enc.goal_position(s.uv_desired, self._image_size),
                                                (len(uv), 2 * s.n_points)).copy()}

    def _features(self, uv, vis):
        """``encode_features`` per member: (M, 3n) float32."""
        out = np.zeros(vis.shape + (3,), dtype=np.float32)
        err = _clip1((uv - self.servo.uv_desired) / self._scale)
        out[..., :2] = np.where(vis[..., None], err, 0.0)
        out[..., 2] = vis
        return out.reshape(len(vis), -1)

    def _normalised(self, uv, vis):
        """``encode_normalised`` per member: (M, 5n) float32."""
        out = np.zeros(vis.shape + (5,), dtype=np.float32)
        err = _clip1((uv - self.servo.uv_desired) / self._scale)
        pos = _clip1((uv - self._centre) / self._half)
        out[..., 0:2] = np.where(vis[..., None], err, 0.0)
        out[..., 2:4] = np.where(vis[..., None], pos, 0.0)
        out[..., 4] = vis
        return out.reshape(len(vis), -1)

    def _estimated(self, uv, vis):
        """``achieved_pixels`` per member: (M, n, 2) [px], a point out of view at its desired
        pixel shifted by the visible points' mean displacement; (M,) whether any is visible."""
        uv_d = self.servo.uv_desired
        count = vis.sum(axis=1)
        total = np.where(vis[..., None], uv - uv_d, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = total / count[:, None]
        est = np.where(vis[..., None], uv, uv_d + shift[:, None, :])
        return est, count > 0

    def _achieved(self, uv, vis):
        """The "goal" observation's achieved_goal per member: (M, 2n) float32."""
        est, seen = self._estimated(uv, vis)
        pos = np.clip((est - self._centre) / self._half, -obs_enc.GOAL_LIMIT, obs_enc.GOAL_LIMIT)
        pos = np.where(seen[:, None, None], pos, obs_enc.GOAL_LIMIT)
        return pos.astype(np.float32).reshape(len(uv), -1)

    def _grid(self, uv, vis):
        """``encode_grid`` per member: (M, 3) float32 (tracked cell scaled, measured flag)."""
        s, i = self.servo, self.servo.geometry.tracked_index
        est, seen = self._estimated(uv, vis)
        tracked = np.where(seen[:, None], est[:, i], 0.0)
        col, row = s._cells(tracked)
        grid = s.geometry.grid
        out = np.zeros((len(uv), 3), dtype=np.float32)
        out[:, 0] = np.where(seen, col / (grid.ncols - 1), 0.0)
        out[:, 1] = np.where(seen, row / (grid.nrows - 1), 0.0)
        out[:, 2] = vis[:, i]
        return out

    # -- actions ---------------------------------------------------------------------------------
    def twist(self, actions) -> np.ndarray:
        """(N, 6) [m/s, rad/s]: the twists of the members' actions (``ActionMap.twist`` per row;
        with ``base = "ibvs"`` IBVS's twist plus the scaled correction, then saturated)."""
        N, am = self.num_envs, self.actions
        if self.action_kind == "discrete":
            idx = np.asarray(actions).reshape(N)
            if not np.all((idx >= 0) & (idx < len(self._table)) & (idx == np.round(idx))):
                raise ValueError(f"discrete actions must be in 0..{len(self._table) - 1}")
            return self._table[idx.astype(np.int64)]
        a = np.clip(np.asarray(actions, dtype=float).reshape(N, 6), -1.0, 1.0)
        twist = a * am.scale
        if self.base == "ibvs":
            s = self.servo
            out = self.ibvs.compute(s.uv, s.visible, s.depth)
            self._base_valid = out.valid
            twist = out.twist + self.residual_scale * twist
        if am.translation_only:
            twist[:, 3:] = 0.0
        return saturate(twist, am.max_linear, am.max_angular)[0]

    # -- Gymnasium API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset every member (or those of ``options["reset_mask"]``, a (N,) bool array).
        ``seed``: an int (member i gets seed + i), a list of N ints or None, or None (the
        first reset: run.seed + i; later: every member's streams go on)."""
        N = self.num_envs
        mask = np.ones(N, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool).reshape(N)
        if isinstance(seed, (int, np.integer)):
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(int(seed))
            seeds = [int(seed) + i for i in range(N)]
        elif seed is None:
            seeds = [None] * N if self._started else [self.config.run.seed + i for i in range(N)]
        else:
            seeds = list(seed)
            if len(seeds) != N:
                raise ValueError(f"{len(seeds)} seeds for {N} environments")
        members = np.flatnonzero(mask)
        self.servo.reset(members, [seeds[m] for m in members.tolist()])
        self._started = True
        self._steps[members] = 0
        self._autoreset[members] = False
        return self._encode(), self._info(np.zeros(N, dtype=bool))

    def step(self, actions):
        N, s = self.num_envs, self.servo
        if not self._started:
            raise RuntimeError("call reset() before step()")
        twist = self.twist(actions)
        rewards_out = np.zeros(N)
        terminated = np.zeros(N, dtype=bool)
        truncated = np.zeros(N, dtype=bool)
        goal = np.zeros(N, dtype=bool)
        restart = self._autoreset.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else np.zeros(N, bool)
        # A member whose first observation already ends its episode (a start inside the
        # tolerance) has nothing to step: it reports the end now.
        stale = ~restart & (s.status != RUNNING)
        live = np.flatnonzero(~restart & ~stale)
        if len(live):
            s.step(twist[live], live)
            self._steps[live] += 1
            g, failed = self._outcome(live)
            goal[live] = g
            term = g | failed | (s.status[live] == CONVERGED)
            terminated[live] = term
            truncated[live] = ~term & (self._steps[live] >= self.max_steps)
            rewards_out[live] = self._reward(live, g, failed)
        if stale.any():
            goal[stale] = self._outcome(np.flatnonzero(stale))[0]
            terminated[stale] = True
        done = terminated | truncated
        info = self._info(goal)
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            ended = np.flatnonzero(done)
            final = self._encode(ended)
            final_obs = np.full(N, None, dtype=object)
            for k, m in enumerate(ended.tolist()):
                final_obs[m] = ({key: v[k] for key, v in final.items()} if isinstance(final, dict)
                                else final[k])
            final_info = {k: v for k, v in info.items()}
            for key in list(final_info):
                if not key.startswith("_"):
                    final_info["_" + key] = done.copy()
            restart = done
        if restart.any():
            r = np.flatnonzero(restart)
            s.reset(r, [None] * len(r))
            self._steps[r] = 0
        obs = self._encode()
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            if done.any():
                info = self._info(goal)
                info.update(final_obs=final_obs, _final_obs=done.copy(), final_info=final_info,
                            _final_info=done.copy())
            self._autoreset[:] = False
        else:
            if restart.any():
                info = self._info(goal)  # the restarted members report their first observation
            self._autoreset = done
        return obs, rewards_out.astype(np.float64), terminated, truncated, info

    def _outcome(self, members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(goal, failed) per member after its step, as ServoGymEnv.step decides them."""
        s = self.servo
        st = s.status[members]
        if self.goal == "converge":
            goal = st == CONVERGED
        else:
            i = s.geometry.tracked_index
            vis = s.visible[members, i]
            col, row = s._cells(np.where(vis[:, None], s.uv[members, i], 0.0))
            goal = vis & (s._area_distance(col, row) == 0)
        failed = (st == TARGET_LOST) | (st == INVALID_COMMAND)
        return goal, failed

    def _reward(self, members: np.ndarray, goal: np.ndarray, failed: np.ndarray) -> np.ndarray:
        s, kind = self.servo, self.reward_kind
        if kind == "eq18":
            r = s.reward[members]
            return np.where(np.isfinite(r), r, rewards.EQ18_NOT_VISIBLE)
        uv, vis = s.uv[members], s.visible[members]
        if kind in rewards.GOAL_REWARDS:
            achieved = self._achieved(uv, vis)
            desired = obs_enc.goal_position(s.uv_desired, self._image_size)
            return rewards.goal_reward(kind, achieved, desired, self._image_size,
                                       self._tolerance_px).astype(np.float64)
        # "dense": progress of |e| over the points visible before and after, minus lost points.
        both = s.prev_visible[members] & vis
        d0 = np.where(both[..., None], s.prev_uv[members] - s.uv_desired, 0.0).reshape(len(members), -1)
        d1 = np.where(both[..., None], uv - s.uv_desired, 0.0).reshape(len(members), -1)
        e0 = np.sqrt(np.einsum("ij,ij->i", d0, d0))
        e1 = np.sqrt(np.einsum("ij,ij->i", d1, d1))
        progress = (e0 - e1) / rewards.DENSE_SCALE_PX
        lost = s.n_points - vis.sum(axis=1)
        r = progress - rewards.DENSE_LOST_PENALTY * lost
        return r + np.where(goal, rewards.DENSE_GOAL_BONUS, 0.0) + np.where(failed, rewards.DENSE_FAILURE_PENALTY, 0.0)

    def _info(self, goal: np.ndarray) -> dict:
        s, N = self.servo, self.num_envs
        status = s.status_names()
        if self.goal == "area1":
            status = np.where(goal, "goal", status).astype(object)
        en = s.error_norm
        info = {"status": status, "iteration": s.iteration.copy(),
                "error_norm": np.where(np.isfinite(en), en, np.inf), "is_success": goal.copy()}
        if self.base == "ibvs":
            info["base_valid"] = self._base_valid.copy()
        for key in list(info):
            info["_" + key] = np.ones(N, dtype=bool)
        return info

    def close(self, **kwargs):
        """Nothing to release: the batch holds numpy arrays only."""
        self.closed = True
