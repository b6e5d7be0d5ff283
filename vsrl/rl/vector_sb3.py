"""The batched servo environment under stable-baselines3's ``VecEnv`` interface.

SB3 (2.x) trains on its own ``stable_baselines3.common.vec_env.VecEnv``, not on a Gymnasium
``VectorEnv``; :class:`SB3VecEnv` is the thin adapter: ``reset() -> obs``, ``step_wait() ->
(obs, rewards, dones, infos)`` with one info dict per member, ``terminal_observation`` in the
info of a member whose episode just ended (SB3's convention; the returned observation is already
the next episode's first) and ``TimeLimit.truncated`` for an episode cut by ``max_steps`` (so
the learner bootstraps from its last observation, SB3's advice on timeouts). The wrapped
:class:`vsrl.rl.vector_env.VectorServoEnv` must use ``autoreset_mode="SameStep"``, which is
SB3's own autoreset. ``seed(s)`` seeds the next reset (member i: s + i).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from .vector_env import VectorServoEnv


class SB3VecEnv(VecEnv):
    """``VecEnv`` over a :class:`VectorServoEnv` (module docstring)."""

    def __init__(self, venv: VectorServoEnv):
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError('SB3 resets in the step that ends an episode: build the VectorServoEnv '
                             'with autoreset_mode="SameStep"')
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self):
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, info = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self.reset_infos = self._split(info)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos = self._split(info)
        if dones.any():
            final = info["final_obs"]
            for i in np.flatnonzero(dones).tolist():
                infos[i]["terminal_observation"] = final[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, infos

    def _split(self, info: dict) -> list[dict[str, Any]]:
        """Gymnasium's dict of arrays -> one dict per member (the plain keys only)."""
        keys = [k for k in info if not k.startswith("_") and k not in ("final_obs", "final_info")]
        return [{k: info[k][i] for k in keys} for i in range(self.num_envs)]

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        method = getattr(self.venv, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
