"""Observation encoders of the Gymnasium servo environment, shared with the policy controller.

Pure functions of a :class:`vsrl.control.ServoObservation` and the task's goal geometry, so
``vsrl.rl.gym_env.ServoGymEnv`` (training) and ``vsrl.rl.policy_controller.PolicyController``
(``vsrl.run``) feed a network exactly the same numbers. Five encodings, by keyword (the first
three are those of the shipped policies, unchanged):

* ``"features"``: (3N,) float32, per point ``[(u - u*) / W, (v - v*) / H, visible]`` - the
  feature error e = s - s* of Eq 1 in image widths / heights (so each entry is in [-1, 1]),
  0 with flag 0 for a point not visible;
* ``"grid"``: (3,) float32 ``[col / (ncols-1), row / (nrows-1), visible]`` - the tracked
  feature's cell as the paper's NN-RL sees it (Fig 4; the inputs of ``vsrl.control.qnet``),
  with the cell of the pixel estimated from the other points when it is out of view (the rule of
  ``vsrl.control.nnrl``: its desired pixel shifted by the visible points' mean displacement),
  and (0, 0, 0) with nothing visible;
* ``"image"``: the wrist camera's image, (H, W, C) uint8 with C = 3 (colour) or 1 (greyscale);
* ``"normalised"``: (5N,) float32, per point ``[(u - u*) / W, (v - v*) / H, (u - c_u) / (W/2),
  (v - c_v) / (H/2), visible]`` with (c_u, c_v) = ((W-1)/2, (H-1)/2) the image centre: the error
  of Eq 1 as in "features" and the point's own position in the image, each in [-1, 1] (clipped)
  - how close a point is to leaving the view, which the error alone does not say; 0 with flag 0
  for a point not visible;
* ``"goal"``: a dict for goal-conditioned learners (HER): ``observation`` the "normalised"
  vector, ``achieved_goal`` (2N,) the measured s as image positions ``[(u - c_u) / (W/2),
  (v - c_v) / (H/2)]`` per point, ``desired_goal`` (2N,) s* in the same units (a point out of
  view: its pixel estimated from the visible points' mean shift, the rule of ``tracked_pixel``;
  nothing visible: every coordinate at ``GOAL_LIMIT``, far from any s*). Goals are in
  [-GOAL_LIMIT, GOAL_LIMIT] (an estimate can lie outside the image).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from vsrl.control import Grid, ServoObservation

OBSERVATIONS = ("features", "grid", "image", "normalised", "goal")
#: Bound of the goal vectors of "goal" (half-image units; 1 is the image border).
GOAL_LIMIT = 2.0


def tracked_pixel(obs: ServoObservation, uv_desired: np.ndarray, index: int) -> tuple[np.ndarray | None, bool]:
    """Pixel (2,) [px] of the tracked point and whether it was measured (True) or estimated
    from the visible points (False); (None, False) with nothing visible. The same rule as
    ``NNRLController.tracked_pixel``."""
    if obs.visible[index]:
        return obs.uv[index], True
    if obs.n_visible > 0:
        shift = np.mean(obs.uv[obs.visible] - uv_desired[obs.visible], axis=0)
        return uv_desired[index] + shift, False
    return None, False


def tracked_cell(obs: ServoObservation, uv_desired: np.ndarray, grid: Grid, index: int):
    """The tracked point's cell (col, row), measured or estimated, and whether it was measured;
    (None, False) with nothing visible."""
    uv, measured = tracked_pixel(obs, uv_desired, index)
    if uv is None:
        return None, False
    return grid.cell_of(float(uv[0]), float(uv[1])), measured


def encode_features(obs: ServoObservation, uv_desired: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(3N,) float32: per point the error (u - u*, v - v*) over (W, H), then the visible flag;
    0, 0, 0 for a point not visible. Clipped to [-1, 1] (a tracked blob can sit a pixel past
    the border)."""
    n = len(uv_desired)
    out = np.zeros((n, 3), dtype=np.float32)
    vis = obs.visible
    scale = np.array(image_size, dtype=float)
    out[vis, :2] = np.clip((obs.uv[vis] - uv_desired[vis]) / scale, -1.0, 1.0)
    out[vis, 2] = 1.0
    return out.reshape(-1)


def image_centre_and_half(image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """((W-1)/2, (H-1)/2) and (W/2, H/2) [px]: pixel centres of a W x H image span
    [-0.5, W-0.5], so (u - c) / half is in [-1, 1] on the image."""
    w, h = float(image_size[0]), float(image_size[1])
    return np.array([(w - 1.0) / 2.0, (h - 1.0) / 2.0]), np.array([w / 2.0, h / 2.0])


def encode_normalised(obs: ServoObservation, uv_desired: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(5N,) float32: per point the error over (W, H), the position about the image centre over
    (W/2, H/2), the visible flag (module docstring); zeros for a point not visible."""
    n = len(uv_desired)
    out = np.zeros((n, 5), dtype=np.float32)
    vis = obs.visible
    scale = np.array(image_size, dtype=float)
    centre, half = image_centre_and_half(image_size)
    uv = obs.uv[vis]
    out[vis, 0:2] = np.clip((uv - uv_desired[vis]) / scale, -1.0, 1.0)
    out[vis, 2:4] = np.clip((uv - centre) / half, -1.0, 1.0)
    out[vis, 4] = 1.0
    return out.reshape(-1)


def goal_position(uv: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(2N,) float32 goal vector of pixels uv (N, 2) [px], clipped to +-GOAL_LIMIT."""
    centre, half = image_centre_and_half(image_size)
    return np.clip((np.asarray(uv, float) - centre) / half, -GOAL_LIMIT, GOAL_LIMIT).astype(np.float32).reshape(-1)


def achieved_pixels(obs: ServoObservation, uv_desired: np.ndarray) -> np.ndarray | None:
    """(N, 2) [px]: the measured pixels, with a point out of view estimated from the visible
    points' mean displacement (``tracked_pixel``'s rule); None with nothing visible."""
    vis = np.asarray(obs.visible, bool)
    if not vis.any():
        return None
    uv = np.array(uv_desired, dtype=float, copy=True)
    shift = np.mean(obs.uv[vis] - uv_desired[vis], axis=0)
    uv[~vis] += shift
    uv[vis] = obs.uv[vis]
    return uv


def encode_goal(obs: ServoObservation, uv_desired: np.ndarray, image_size: tuple[int, int]) -> dict:
    """The "goal" dict (module docstring): observation, achieved_goal, desired_goal."""
    uv = achieved_pixels(obs, uv_desired)
    n = len(uv_desired)
    achieved = (np.full(2 * n, GOAL_LIMIT, dtype=np.float32) if uv is None
                else goal_position(uv, image_size))
    return {"observation": encode_normalised(obs, uv_desired, image_size),
            "achieved_goal": achieved,
            "desired_goal": goal_position(uv_desired, image_size)}


def goal_pixel_distance(achieved: np.ndarray, desired: np.ndarray,
                        image_size: tuple[int, int]) -> np.ndarray:
    """|s - s*| [px] (Eq 1's norm over all 2N coordinates) of goal vectors (..., 2N) of the
    "goal" observation; (...,) float64, vectorised over the leading axes."""
    _, half = image_centre_and_half(image_size)
    a = np.asarray(achieved, dtype=np.float64)
    d = np.asarray(desired, dtype=np.float64)
    diff = (a - d).reshape(*a.shape[:-1], -1, 2) * half
    return np.sqrt(np.sum(diff * diff, axis=(-2, -1)))


def encode_grid(obs: ServoObservation, uv_desired: np.ndarray, grid: Grid, index: int) -> np.ndarray:
    """(3,) float32 ``[col / (ncols-1), row / (nrows-1), measured]`` of the tracked point."""
    cell, measured = tracked_cell(obs, uv_desired, grid, index)
    if cell is None:
        return np.zeros(3, dtype=np.float32)
    col, row = grid.scaled(cell)
    return np.array([col, row, 1.0 if measured else 0.0], dtype=np.float32)


def encode_image(image: np.ndarray) -> np.ndarray:
    """(H, W, C) uint8: a copy of the image with a channel axis (greyscale gets C = 1). A copy:
    the renderer may reuse its buffer, and an agent keeps the observations it was given."""
    image = np.array(image, dtype=np.uint8, copy=True)
    return image[:, :, None] if image.ndim == 2 else image


def space(kind: str, n_points: int, width: int, height: int, greyscale: bool) -> spaces.Space:
    """The space of an encoding (``OBSERVATIONS``): a Box, or a Dict for "goal"."""
    if kind == "features":
        low = np.tile(np.array([-1.0, -1.0, 0.0], dtype=np.float32), n_points)
        return spaces.Box(low, np.ones(3 * n_points, dtype=np.float32), dtype=np.float32)
    if kind == "grid":
        return spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float32)
    if kind == "image":
        return spaces.Box(0, 255, shape=(height, width, 1 if greyscale else 3), dtype=np.uint8)
    if kind == "normalised":
        low = np.tile(np.array([-1.0, -1.0, -1.0, -1.0, 0.0], dtype=np.float32), n_points)
        return spaces.Box(low, np.ones(5 * n_points, dtype=np.float32), dtype=np.float32)
    if kind == "goal":
        goal = spaces.Box(-GOAL_LIMIT, GOAL_LIMIT, shape=(2 * n_points,), dtype=np.float32)
        return spaces.Dict({"observation": space("normalised", n_points, width, height, greyscale),
                            "achieved_goal": goal, "desired_goal": goal})
    raise ValueError(f"unknown observation {kind!r}; known: {', '.join(OBSERVATIONS)}")


def encode(kind: str, obs: ServoObservation, image: np.ndarray | None, uv_desired: np.ndarray,
           grid: Grid, index: int) -> np.ndarray:
    """The encoding ``kind`` of one observation (``image`` is needed by "image" only)."""
    if kind == "features":
        return encode_features(obs, uv_desired, (grid.width_px, grid.height_px))
    if kind == "grid":
        return encode_grid(obs, uv_desired, grid, index)
    if kind == "image":
        return encode_image(image)
    if kind == "normalised":
        return encode_normalised(obs, uv_desired, (grid.width_px, grid.height_px))
    if kind == "goal":
        return encode_goal(obs, uv_desired, (grid.width_px, grid.height_px))
    raise ValueError(f"unknown observation {kind!r}; known: {', '.join(OBSERVATIONS)}")
