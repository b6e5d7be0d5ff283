"""Learned controllers built on IBVS (issue 24.4): a bounded residual on IBVS's twist, and an
IBVS whose gain a policy chooses. Pure: the policy and its observation encoder are callables
handed in by the rl layer (``vsrl.rl.learned``); nothing here knows torch or files.

Residual (:class:`ResidualIBVS`): the twist of one iteration is

    v = sat( v_ibvs + phi(|e|) * diag(b) a ),   a in [-1, 1]^6 the policy's action,

with ``v_ibvs`` IBVS's Eq 5 twist, ``b`` the correction bounds (m/s x 3, rad/s x 3),
``phi`` a fade from 1 (far from the goal, or a point out of view) to 0 (within
``fade_px[0]`` pixels of s*) and ``sat`` IBVS's common-factor saturation. Near the goal the
residual is off, so IBVS's own convergence to the 1 px tolerance is untouched (a small
constant correction would otherwise hold the error at a steady offset: IBVS removes only
``lambda`` of the error per iteration). When IBVS has no command (fewer than ``min_points``
points in view, or a rank-deficient L) the base is the *fallback*: a rotation that turns the
camera toward the visible points' centroid (``centring_twist``, "centre"), nothing ("hold"),
or a zero base on which the policy's correction alone acts, with its own bound
``fallback_max_angular`` on the rotation ("policy": the policy learns the fallback too).

A zero action gives IBVS's own output object, bit for bit (tests/test_learned_controllers.py).

Gain (:class:`GainIBVS`): the policy's scalar action a in [-1, 1] picks the per-iteration gain
``lambda = lam_min (lam_max / lam_min)^((a + 1) / 2)`` (log-uniform) of Eq 5 for this
iteration; the same fallback when IBVS has no command.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vsrl.util import checks as _checks

from .ibvs import IBVS, saturate
from .observation import ControlInfo, ControlOutput, ServoObservation

FALLBACKS = ("centre", "hold", "policy")


@dataclass(frozen=True)
class ResidualSettings:
    """How a learned action enters IBVS's command.

    Attributes:
        max_linear: bound of the residual's translation per axis [m/s].
        max_angular: bound of the residual's rotation per axis [rad/s].
        fade_px: (low, high) [px]: the residual's weight is 0 for an error norm |e| <= low,
            1 for |e| >= high (and whenever a point is out of view), linear between.
        fallback: the base twist when IBVS has no command: "centre" (turn toward the visible
            points), "hold" (zero) or "policy" (zero, the correction alone acting).
        centre_gain: the centring rotation's gain per iteration, in (0, 1]: the fraction of
            the visible centroid's angular offset from the optical axis turned per iteration.
        fallback_max_angular: with fallback "policy", the bound of the correction's rotation
            per axis [rad/s] while IBVS has no command (its translation keeps max_linear).
    """

    max_linear: float = 0.02
    max_angular: float = math.radians(5.0)
    fade_px: tuple[float, float] = (10.0, 40.0)
    fallback: str = "centre"
    centre_gain: float = 0.1
    fallback_max_angular: float = math.radians(5.0)

    def __post_init__(self) -> None:
        _checks.non_negative("max_linear", self.max_linear)
        _checks.non_negative("max_angular", self.max_angular)
        lo, hi = (float(x) for x in self.fade_px)
        if not 0.0 <= lo < hi:
            raise _checks.SettingError("fade_px", self.fade_px, "must be (low, high) with 0 <= low < high")
        object.__setattr__(self, "fade_px", (lo, hi))
        _checks.choice("fallback", self.fallback, FALLBACKS)
        if not 0.0 < _checks.real("centre_gain", self.centre_gain) <= 1.0:
            raise _checks.SettingError("centre_gain", self.centre_gain, "must be in (0, 1]")
        _checks.non_negative("fallback_max_angular", self.fallback_max_angular)

    @property
    def bounds(self) -> np.ndarray:
        """(6,) the correction per unit action: max_linear x 3 [m/s], max_angular x 3 [rad/s]."""
        return np.array([self.max_linear] * 3 + [self.max_angular] * 3)

    @property
    def fallback_bounds(self) -> np.ndarray:
        """(6,) the correction per unit action while the "policy" fallback drives."""
        return np.array([self.max_linear] * 3 + [self.fallback_max_angular] * 3)

    def describe(self) -> dict:
        return {"max_linear": self.max_linear, "max_angular_deg": math.degrees(self.max_angular),
                "fade_px": list(self.fade_px), "fallback": self.fallback, "centre_gain": self.centre_gain,
                "fallback_max_angular_deg": math.degrees(self.fallback_max_angular)}

    @classmethod
    def from_description(cls, d: dict) -> ResidualSettings:
        return cls(float(d["max_linear"]), math.radians(float(d["max_angular_deg"])),
                   tuple(d["fade_px"]), str(d["fallback"]), float(d["centre_gain"]),
                   math.radians(float(d.get("fallback_max_angular_deg", 5.0))))


def fade(obs: ServoObservation, uv_desired: np.ndarray, fade_px: tuple[float, float]) -> float:
    """The residual's weight in [0, 1] (module docstring): 1 unless every point is visible,
    then linear in the error norm |s - s*| [px] from 0 at fade_px[0] to 1 at fade_px[1]."""
    if not obs.visible.all():
        return 1.0
    e = (obs.uv - uv_desired).ravel()
    norm = math.sqrt(e.dot(e))
    lo, hi = fade_px
    return min(1.0, max(0.0, (norm - lo) / (hi - lo)))


def centring_twist(obs: ServoObservation, intrinsics, gain: float, dt: float,
                   max_angular: float) -> np.ndarray | None:
    """A rotation (6,) [rad/s] turning the optical axis toward the visible points' centroid,
    ``gain`` of its angular offset per iteration of ``dt`` [s], bounded by ``max_angular``;
    None with nothing visible.

    With the centroid at normalised coordinates (x, y) = ((u - u0) / fu, (v - v0) / fv), a
    rotation wy = +atan(x), wx = -atan(y) moves it toward the image centre (the rotational
    columns of Eq 12 at small x, y: x' ~ -wy, y' ~ wx).
    """
    if not obs.visible.any():
        return None
    u, v = obs.uv[obs.visible].mean(axis=0)
    x = (float(u) - intrinsics.u0) / intrinsics.fu
    y = (float(v) - intrinsics.v0) / intrinsics.fv
    twist = np.zeros(6)
    twist[3] = -(gain / dt) * math.atan(y)
    twist[4] = (gain / dt) * math.atan(x)
    return saturate(twist, math.inf, max_angular)[0]


class _Fallback:
    """IBVS and the fallback base shared by the residual and the gain controllers."""

    def __init__(self, ibvs: IBVS, settings: ResidualSettings):
        self.ibvs, self.settings = ibvs, settings

    def base(self, obs: ServoObservation, out: ControlOutput) -> ControlOutput:
        """IBVS's output if it has a command, else the fallback's (valid if it moves)."""
        if out.valid or self.settings.fallback == "hold":
            return out
        if self.settings.fallback == "policy":
            if not obs.visible.any():
                return out
            return ControlOutput(np.zeros(6), True, "policy fallback: " + out.reason,
                                 dataclasses.replace(out.info, controller="fallback"))
        cfg = self.ibvs.config
        twist = centring_twist(obs, self.ibvs.intrinsics, self.settings.centre_gain, cfg.dt, cfg.max_angular)
        if twist is None:
            return out
        return ControlOutput(twist, True, "centring: " + out.reason,
                             dataclasses.replace(out.info, controller="centre"))


class ResidualIBVS(_Fallback):
    """IBVS plus a learned, bounded, fading correction (module docstring).

    Args:
        ibvs: the base IBVS (its gain, adaptive or not, its saturation bounds).
        settings: :class:`ResidualSettings`.
        policy: action (6,) in [-1, 1] of an encoded observation (None: zero action).
        encode: ``encode(obs, base_output, weight) -> observation vector`` of the policy.
    """

    learner = None

    def __init__(self, ibvs: IBVS, settings: ResidualSettings,
                 policy: Callable[[np.ndarray], np.ndarray] | None = None,
                 encode: Callable[[ServoObservation, ControlOutput, float], np.ndarray] | None = None):
        super().__init__(ibvs, settings)
        self.policy, self.encode = policy, encode

    def reset(self) -> None:
        """Nothing to forget: the policy is a function of the current observation."""

    def step_inputs(self, obs: ServoObservation) -> tuple[ControlOutput, float]:
        """(base output, residual weight) of one observation: what the policy is shown."""
        base = self.base(obs, self.ibvs.compute(obs))
        return base, fade(obs, self.ibvs.uv_desired, self.settings.fade_px)

    def compute(self, obs: ServoObservation) -> ControlOutput:
        if obs.converged:
            return ControlOutput.zero(True, "converged", ControlInfo(controller="residual"))
        base, weight = self.step_inputs(obs)
        if self.policy is None or weight == 0.0:
            return base
        action = self.policy(self.encode(obs, base, weight))
        return self.combine(base, action, weight)

    def combine(self, base: ControlOutput, action, weight: float) -> ControlOutput:
        """``sat(base + weight * bounds * clip(action))``; ``base`` itself for a zero
        correction. With no base command (nothing visible) the residual does not act
        either: the environment would not apply it."""
        a = np.clip(np.asarray(action, dtype=float).reshape(6), -1.0, 1.0)
        if not base.valid or weight == 0.0 or not a.any():
            return base
        bounds = self.settings.fallback_bounds if base.info.controller == "fallback" else self.settings.bounds
        correction = weight * bounds * a
        if self.ibvs.config.translation_only:
            correction[3:] = 0.0
        cfg = self.ibvs.config
        twist, _ = saturate(base.twist + correction, cfg.max_linear, cfg.max_angular)
        return ControlOutput(twist, True, base.reason,
                             dataclasses.replace(base.info, controller="residual"))


class GainIBVS(_Fallback):
    """IBVS whose per-iteration gain a policy picks (module docstring).

    Args:
        ibvs: the base IBVS (its interaction mode and bounds; its own gain is replaced).
        settings: the fallback's settings (:class:`ResidualSettings`; the bounds unused).
        lam_range: (lam_min, lam_max), per-iteration gains in (0, 1].
        policy: action (1,) in [-1, 1] of an encoded observation (None: a = 0, the geometric
            middle of the range).
        encode: ``encode(obs) -> observation vector`` of the policy.
    """

    learner = None

    def __init__(self, ibvs: IBVS, settings: ResidualSettings, lam_range: tuple[float, float],
                 policy: Callable[[np.ndarray], np.ndarray] | None = None,
                 encode: Callable[[ServoObservation], np.ndarray] | None = None):
        super().__init__(ibvs, settings)
        if settings.fallback == "policy":
            raise _checks.SettingError("fallback", settings.fallback, "a gain policy has no twist to fall back on")
        lo, hi = (float(x) for x in lam_range)
        if not 0.0 < lo < hi <= 1.0:
            raise _checks.SettingError("lam_range", lam_range, "must be (low, high) with 0 < low < high <= 1")
        self.lam_range = (lo, hi)
        self.policy, self.encode = policy, encode
        self._config = ibvs.config

    def reset(self) -> None:
        """Nothing to forget."""

    def gain(self, action) -> float:
        """The per-iteration gain of an action in [-1, 1] (log-uniform over lam_range)."""
        a = float(np.clip(np.asarray(action, dtype=float).reshape(-1)[0], -1.0, 1.0))
        lo, hi = self.lam_range
        return lo * (hi / lo) ** (0.5 * (a + 1.0))

    def with_gain(self, obs: ServoObservation, lam: float) -> ControlOutput:
        """Eq 5 at the constant gain ``lam`` for this observation (the fallback without a command)."""
        self.ibvs.config = dataclasses.replace(self._config, lam=lam, adaptive=None)
        try:
            return self.base(obs, self.ibvs.compute(obs))
        finally:
            self.ibvs.config = self._config

    def compute(self, obs: ServoObservation) -> ControlOutput:
        if obs.converged:
            return ControlOutput.zero(True, "converged", ControlInfo(controller="gain"))
        action = np.zeros(1) if self.policy is None else self.policy(self.encode(obs))
        return self.with_gain(obs, self.gain(action))
