"""Learned controllers of issue 24.4: what a policy of each kind sees and does, the controller
that runs it in ``vsrl.run``, and the Gymnasium environment it is trained in. One module, so
the encodings of training and of ``vsrl.run`` are the same functions.

Three kinds (a policy file's ``controller.kind``, ``vsrl.rl.policy_file``):

* ``"residual"``: :class:`vsrl.control.residual.ResidualIBVS` - IBVS (the policy file's own
  gain settings, e.g. ViSP-style adaptive) plus a bounded, fading correction (6,) from the
  policy, and the centring fallback while IBVS has no command. Observation (20,) float32
  (:func:`encode_residual`): the feature error of ``observation_encoding.encode_features``
  (12: per point (u - u*) / W, (v - v*) / H, visible), the base twist over IBVS's bounds (6),
  whether IBVS (not the fallback) commands (1) and the residual's weight (1).
* ``"gain"``: :class:`vsrl.control.residual.GainIBVS` - the policy picks IBVS's gain per
  iteration. Observation (14,) (:func:`encode_gain`): the feature error (12), log10 of the
  error norm over 1000 px (1; 0 with a point out of view) and the visible fraction (1).
* ``"end_to_end"``: :class:`EndToEndController` - the twist itself, a in [-1, 1]^6 times
  ``bounds``, then IBVS's saturation. Observation (15,) (:func:`encode_end_to_end`): the
  feature error (12), the visible points' centroid relative to the image centre over (W, H)
  (2) and the visible fraction (1).

Training environment (:class:`LearnedServoEnv`): a task's ``ServoEnv`` (free camera, exact
features and pixel noise in the recipes), each episode from a start drawn uniformly in a box
around one of several nominal starts (both paper starts), the controller of the kind built
from the same settings as in ``vsrl.run``, and a dense normalised reward (:func:`cost`):

    r = 10 (c_prev - c_now) - 0.01 + 1 [success] - 1 [failure],

with ``c`` the mean over points of min(|s_i - s_i*| / D, 1) (D the image diagonal; 1 for a
point out of view): progress pays, a step costs, so a faster convergence earns more.
Success: the servo converges (error under ``controller.tolerance_px``); for "end_to_end" it
must also be still (the twist under ``still`` of its bounds), ManiSkill's rule. Failure: the
target lost or a plant fault. A step budget ends an episode ``truncated``.
"""

from __future__ import annotations

import math

import numpy as np

from vsrl.control.ibvs import IBVS, AdaptiveGain, IBVSConfig, saturate
from vsrl.control.observation import ControlInfo, ControlOutput, ServoObservation
from vsrl.control.residual import GainIBVS, ResidualIBVS, ResidualSettings

from .observation_encoding import encode_features

KINDS = ("residual", "gain", "end_to_end")
OBS_SIZE = {"residual": 8, "gain": 2, "end_to_end": 3}  # + 3 per point


# -- IBVS settings in a policy file ------------------------------------------------------------
def describe_ibvs(cfg: IBVSConfig) -> dict:
    """JSON facts of the base IBVS a residual / gain policy was trained on."""
    a = cfg.adaptive
    return {"lam": cfg.lam, "interaction": cfg.interaction, "max_linear": cfg.max_linear,
            "max_angular_deg": math.degrees(cfg.max_angular), "min_points": cfg.min_points,
            "adaptive": None if a is None else [a.lam_0, a.lam_inf, a.slope],
            "translation_only": cfg.translation_only}


def ibvs_config(d: dict, dt: float) -> IBVSConfig:
    """The IBVSConfig of :func:`describe_ibvs`'s facts, at the task's control period ``dt`` [s]."""
    return IBVSConfig(lam=float(d["lam"]), dt=dt, interaction=str(d["interaction"]),
                      max_linear=float(d["max_linear"]), max_angular=math.radians(float(d["max_angular_deg"])),
                      adaptive=None if d["adaptive"] is None else AdaptiveGain(*map(float, d["adaptive"])),
                      translation_only=bool(d["translation_only"]), min_points=int(d["min_points"]))


# -- encodings -------------------------------------------------------------------------------------
def encode_residual(obs: ServoObservation, base: ControlOutput, weight: float, uv_desired, image_size,
                    ibvs_cfg: IBVSConfig) -> np.ndarray:
    """(3N + 8,) float32 of the residual policy (module docstring)."""
    scale = np.array([ibvs_cfg.max_linear] * 3 + [ibvs_cfg.max_angular] * 3)
    twist = np.clip(base.twist / scale, -1.0, 1.0)
    ibvs_on = 1.0 if base.valid and base.info.controller == "ibvs" else 0.0
    return np.concatenate([encode_features(obs, uv_desired, image_size), twist,
                           [ibvs_on, weight]]).astype(np.float32)


def encode_gain(obs: ServoObservation, uv_desired, image_size) -> np.ndarray:
    """(3N + 2,) float32 of the gain policy (module docstring)."""
    if obs.visible.all():
        e = (obs.uv - uv_desired).ravel()
        log_e = math.log10(max(math.sqrt(e.dot(e)), 1e-3) / 1000.0)
    else:
        log_e = 0.0
    return np.concatenate([encode_features(obs, uv_desired, image_size),
                           [log_e, obs.visible.mean()]]).astype(np.float32)


def encode_end_to_end(obs: ServoObservation, uv_desired, image_size) -> np.ndarray:
    """(3N + 3,) float32 of the end-to-end policy (module docstring)."""
    w, h = image_size
    centre = np.zeros(2)
    if obs.visible.any():
        centre = (obs.uv[obs.visible].mean(axis=0) - np.array([w, h]) / 2.0) / np.array([w, h])
    return np.concatenate([encode_features(obs, uv_desired, image_size), np.clip(centre, -1, 1),
                           [obs.visible.mean()]]).astype(np.float32)


# -- controllers -----------------------------------------------------------------------------------
class EndToEndController:
    """The policy's twist: ``sat(bounds * clip(a))`` (IBVS's saturation bounds)."""

    learner = None

    def __init__(self, policy, encode, bounds: np.ndarray, max_linear: float, max_angular: float):
        self.policy, self.encode = policy, encode
        self.bounds = np.asarray(bounds, dtype=float)
        self.max_linear, self.max_angular = max_linear, max_angular

    def reset(self) -> None:
        """Nothing to forget."""

    def twist(self, action) -> np.ndarray:
        a = np.clip(np.asarray(action, dtype=float).reshape(6), -1.0, 1.0)
        return saturate(self.bounds * a, self.max_linear, self.max_angular)[0]

    def compute(self, obs: ServoObservation) -> ControlOutput:
        if obs.converged:
            return ControlOutput.zero(True, "converged", ControlInfo(controller="policy"))
        return ControlOutput(self.twist(self.policy(self.encode(obs))), True, "",
                             ControlInfo(controller="policy"))


def build(spec: dict, cfg, context, policy=None):
    """The controller of a policy description's ``controller`` section ``spec`` for a task
    (``cfg``: its TaskConfig; ``context``: its ControllerContext); ``policy`` maps an encoded
    observation to an action (None: the zero action, the base controller alone)."""
    kind = spec["kind"]
    uv_d = np.asarray(context.uv_desired, dtype=float)
    size = (cfg.scene.width, cfg.scene.height)
    dt = cfg.scene.control_dt
    if kind == "end_to_end":
        ib = cfg.ibvs
        return EndToEndController(policy or (lambda x: np.zeros(6)),
                                  lambda obs: encode_end_to_end(obs, uv_d, size),
                                  np.asarray(spec["bounds"], dtype=float), ib.max_linear, ib.max_angular)
    icfg = ibvs_config(spec["ibvs"], dt)
    ibvs = IBVS(icfg, context.intrinsics, uv_d, context.Z_desired)
    settings = ResidualSettings.from_description(spec["residual"])
    if kind == "residual":
        return ResidualIBVS(ibvs, settings, policy,
                            lambda obs, base, weight: encode_residual(obs, base, weight, uv_d, size, icfg))
    if kind == "gain":
        return GainIBVS(ibvs, settings, tuple(spec["lam_range"]), policy,
                        lambda obs: encode_gain(obs, uv_d, size))
    raise ValueError(f"unknown learned controller kind {kind!r}; known: {', '.join(KINDS)}")


def observation_size(kind: str, n_points: int) -> int:
    return 3 * n_points + OBS_SIZE[kind]


def action_size(kind: str) -> int:
    return 1 if kind == "gain" else 6


# -- reward ----------------------------------------------------------------------------------------
def cost(obs: ServoObservation, uv_desired, diagonal_px: float) -> float:
    """Mean over points of min(|s_i - s_i*| / D, 1), 1 for a point out of view (in [0, 1])."""
    d = np.ones(obs.n_points)
    vis = obs.visible
    if vis.any():
        d[vis] = np.minimum(np.linalg.norm(obs.uv[vis] - uv_desired[vis], axis=1) / diagonal_px, 1.0)
    return float(d.mean())


# -- training environment --------------------------------------------------------------------------
def _gym():
    import gymnasium as gym

    return gym


class LearnedServoEnv(_gym().Env):
    """A learned controller's training environment (module docstring).

    Args:
        spec: the ``controller`` section the policy file will carry (kind, IBVS, residual...).
        task, overrides: the task file and ``--set``-style overrides.
        starts: nominal starts [(position [m], rpy [deg]), ...], one drawn per episode.
        box: (position half-width [m], angle half-width [deg]) of the uniform start box.
        max_steps: the step budget of an episode.
        still: end-to-end success needs |a| (the action's infinity norm) under it.
    """

    metadata = {"render_modes": []}

    def __init__(self, spec: dict, task: str, overrides=(), starts=(), box=(0.05, 5.0),
                 max_steps: int = 400, still: float = 0.05):
        from gymnasium import spaces

        from vsrl.servo.env import ServoEnv

        from .gym_env import load_task

        cfg, source = load_task(task, [*overrides, 'run.rerun="off"'])
        self.config, self.spec = cfg, spec
        self.kind = spec["kind"]
        self.servo = ServoEnv(cfg, source)
        self.servo.max_iterations = max_steps + 1
        self.controller = build(spec, cfg, self.servo.controller_context())
        self.starts = [(np.asarray(p, float), np.asarray(r, float)) for p, r in starts] or \
            [(np.asarray(cfg.start.position, float), np.asarray(cfg.start.rpy_deg, float))]
        self.box = (float(box[0]), float(box[1]))
        self.max_steps, self.still = int(max_steps), float(still)
        self.uv_desired = np.asarray(self.servo.uv_desired, dtype=float)
        self.diagonal = math.hypot(cfg.scene.width, cfg.scene.height)
        n = len(self.uv_desired)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(observation_size(self.kind, n),), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(action_size(self.kind),), dtype=np.float32)
        self._step = None

    def _encode(self, obs: ServoObservation) -> np.ndarray:
        c = self.controller
        if self.kind == "residual":
            self._base, self._weight = c.step_inputs(obs)
            return c.encode(obs, self._base, self._weight)
        return c.encode(obs)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        from vsrl.servo.env import PlantError  # the servo layer re-exports the plant's error

        rng = self.np_random
        for attempt in range(100):  # an arm may not reach a drawn start: draw again
            pos, rpy = self.starts[int(rng.integers(len(self.starts)))]
            dp = rng.uniform(-self.box[0], self.box[0], 3)
            dr = rng.uniform(-self.box[1], self.box[1], 3)
            self.servo.task.set_start_pose(pos + dp, rpy + dr)
            try:
                self._step = self.servo.reset(seed=int(rng.integers(2**31)))
                break
            except PlantError:
                if attempt == 99:
                    raise
        self._t = 0
        self._cost = cost(self._step.features, self.uv_desired, self.diagonal)
        return self._encode(self._step.features), {}

    def _twist(self, action) -> np.ndarray:
        c, obs = self.controller, self._step.features
        if self.kind == "residual":
            return c.combine(self._base, action, self._weight).twist
        if self.kind == "gain":
            return c.with_gain(obs, c.gain(action)).twist
        return c.twist(action)

    def step(self, action):
        from vsrl.servo.env import CONVERGED, PLANT_FAULTS, STALE_MEASUREMENTS, TARGET_LOST

        now = self.servo.step(self._twist(action))
        self._step, self._t = now, self._t + 1
        c = cost(now.features, self.uv_desired, self.diagonal)
        r = 10.0 * (self._cost - c) - 0.01
        self._cost = c
        success = now.status == CONVERGED
        if self.kind == "end_to_end" and success:
            success = float(np.max(np.abs(action))) < self.still
        failed = now.status in (TARGET_LOST, STALE_MEASUREMENTS) or now.status in PLANT_FAULTS
        r += 1.0 if success else (-1.0 if failed else 0.0)
        terminated = success or failed or (now.last and now.status != "max_iterations")
        truncated = not terminated and self._t >= self.max_steps
        info = {"is_success": bool(success), "status": now.status}
        obs = self._encode(now.features) if not (now.last and now.status in PLANT_FAULTS) else \
            np.zeros(self.observation_space.shape, np.float32)
        return obs, r, terminated, truncated, info

    def close(self):
        self.servo.close()
