"""Rewards of the Gymnasium servo environment, by keyword.

* ``"eq18"``: the paper's Eq 18 on the tracked feature's cell, towards area 1
  (``ServoStep.reward``: +100 inside, +30 closer, -30 farther, 0 same distance). Where Eq 18 is
  undefined - the tracked feature not visible before or after the step (``ServoStep.reward`` is
  NaN) - it pays Eq 18's "farther" (-30): hiding the tracked feature must never pay better than
  moving it away, or an agent learns to lose it.
* ``"dense"``: shaped progress on the whole error of Eq 1,
  ``(|e_k| - |e_k+1|) / 10 px - 1 x (points not visible after the step)``, with both norms over
  the points visible in both observations (so a point entering or leaving view does not jump
  the norm), plus +10 when the goal is reached and -10 when the episode fails (target lost or
  a plant fault). 10 px is about one NN-RL action's displacement of a point (1 deg on the
  paper's clock), so a good step pays ~+1 and each lost point costs as much.
* ``"sparse"``: 0 when the goal is reached, else -1 (the reward HER is made for): reached when
  |s - s*| (Eq 1's norm over all 2N coordinates, in px) is under ``controller.tolerance_px``,
  with s the "goal" observation's achieved goal (a point out of view estimated from the
  others, ``vsrl.rl.observation_encoding.encode_goal``).
* ``"distance"``: ``-|s - s*| / (sqrt(N) x half diagonal)``: minus the RMS distance of a point
  from its desired pixel in half image diagonals (0 at the goal, about -1 for points a half
  diagonal off; 400 px on 640 x 480).

"sparse" and "distance" are functions of (achieved goal, desired goal) alone, so
``goal_reward`` is the env's ``compute_reward`` for relabelled goals, vectorised.
"""

from __future__ import annotations

import math

import numpy as np

from vsrl.control import RewardConfig, ServoObservation

from .observation_encoding import goal_pixel_distance

REWARDS = ("eq18", "dense", "sparse", "distance")
#: Rewards that are functions of (achieved goal, desired goal): those ``compute_reward`` gives.
GOAL_REWARDS = ("sparse", "distance")
#: Eq 18's payout where it is undefined (tracked feature not visible): "farther".
EQ18_NOT_VISIBLE = RewardConfig().farther
DENSE_SCALE_PX = 10.0
DENSE_LOST_PENALTY = 1.0
DENSE_GOAL_BONUS = 10.0
DENSE_FAILURE_PENALTY = -10.0


def eq18(step_reward: float) -> float:
    """Eq 18 (``ServoStep.reward``), with NaN (tracked feature not visible) paid as "farther"."""
    return float(step_reward) if math.isfinite(step_reward) else float(EQ18_NOT_VISIBLE)


def dense(before: ServoObservation, after: ServoObservation, uv_desired: np.ndarray,
          goal: bool = False, failed: bool = False) -> float:
    """The shaped reward of one step from ``before`` to ``after`` (module docstring)."""
    both = before.visible & after.visible
    progress = 0.0
    if both.any():
        e0 = np.linalg.norm(before.uv[both] - uv_desired[both])
        e1 = np.linalg.norm(after.uv[both] - uv_desired[both])
        progress = float(e0 - e1) / DENSE_SCALE_PX
    lost = after.n_points - after.n_visible
    r = progress - DENSE_LOST_PENALTY * lost
    if goal:
        r += DENSE_GOAL_BONUS
    if failed:
        r += DENSE_FAILURE_PENALTY
    return float(r)


def goal_reward(kind: str, achieved: np.ndarray, desired: np.ndarray, image_size: tuple[int, int],
                tolerance_px: float) -> np.ndarray:
    """Reward ``kind`` ("sparse" | "distance", module docstring) of goal vectors (..., 2N) of
    the "goal" observation: (...,) float32, vectorised over the leading axes (HER's batches)."""
    d = goal_pixel_distance(achieved, desired, image_size)
    if kind == "sparse":
        return -(d >= tolerance_px).astype(np.float32)
    if kind == "distance":
        n_points = np.shape(achieved)[-1] // 2
        half_diagonal = 0.5 * math.hypot(float(image_size[0]), float(image_size[1]))
        return (-d / (math.sqrt(n_points) * half_diagonal)).astype(np.float32)
    raise ValueError(f"reward {kind!r} is not a goal reward; goal rewards: {', '.join(GOAL_REWARDS)}")
