"""Camera twist -> joint velocities, with the safety rules of a real Cartesian velocity interface.

qdot = J^T (J J^T + mu^2 I)^-1 v_c  (damped least squares), with J the (6, n) Jacobian of the
optical frame expressed in that frame (Pinocchio LOCAL), v_c = [vx vy vz wx wy wz] in m/s, rad/s.

Rules, applied in this order:
1. a non-finite twist is rejected: zero joint velocity, INVALID_COMMAND;
2. near a singularity (condition number of J between `cond_soft` and `cond_hard`) the command
   is scaled down linearly to zero; at `cond_hard` the arm halts (SINGULARITY_HALT);
3. joint speed limits are enforced by one uniform scale of the whole qdot, so the direction of
   the camera motion is kept;
4. a joint inside `limit_margin_rad` of a position limit and commanded toward it halts the whole
   motion (JOINT_LIMIT_HALT): moving the other joints alone would bend the camera path.

Redundant arms (n > 6, the 7-DOF Panda). The DLS solution is the minimum-norm one: it never
moves the arm along its self-motion manifold on purpose, but the posture it ends in depends on
the path, and over a long servo the elbow can wander toward a joint limit. So a bounded
secondary motion pulls the arm toward a rest posture (the scene's `home` keyframe, the
well-conditioned posture its IK starts from):

    qdot_null = N k (q_rest - q),  N = I - J^+ J  (exact pseudo-inverse, from the SVD of J),

capped to `nullspace_speed_fraction` of the joint speed limit and faded with the singularity
scale of rule 2. J N = 0, so the camera twist is unchanged (to rounding), and with a zero twist
|q - q_rest| never grows (d/dt |q_rest - q|^2 / 2 = -k e^T N e <= 0). It is added after the DLS
solve and before rules 3 and 4, so the speed limit and the joint-limit halt apply to the sum.
For n = 6 the null space is empty and the term is skipped entirely: the 6-DOF mapping is
numerically the same as without it.

The safe envelope (``envelope = "scale"``, opt-in; the task key ``scene.twist_envelope``). Rules
2 and 4 above halt the arm, which ends a servo episode; an exploring learner commanding random
twists meets them within a few steps. MoveIt Servo instead slows the command as the arm nears a
singularity or a joint limit and lets it move away freely. In this mode rules 2 and 4 become:

2'. singularity: the condition number is estimated a small joint step (`singularity_step_rad`)
    along the commanded joint motion; only if it grows there (the motion heads toward the
    singularity) is qdot scaled by the linear factor of rule 2 (1 at `cond_soft`, 0 at and past
    `cond_hard`). A motion that lowers the condition number is not slowed, so the arm can
    always leave. (MoveIt Servo's ``velocityScalingFactorForSingularity`` makes the same
    toward/away decision from a step along the least singular direction; it still halts at
    the hard threshold, this mode does not.)
4'. joint limits: for each joint moving toward a limit, with d its distance to the edge of
    the limit margin [rad], the factor min(1, d / (|qdot_i| `limit_horizon_s`)) - the speed
    that would reach the margin's edge in `limit_horizon_s` - and 0 at or inside the margin;
    the whole qdot is scaled by the smallest factor (direction kept, as rule 3). Joints moving
    away from their limits impose nothing. Held over a re-map interval no longer than
    `limit_horizon_s`, the scaled motion does not cross the margin's edge.

Neither rule halts: the status is OK (INVALID_COMMAND still rejects a non-finite twist) and
`scale` reports the product of every factor applied, in [0, 1]. The default, ``"halt"``, is
the mapping above, unchanged bit for bit.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from vsrl.sim.status import Status
from vsrl.util.small_linalg import singular_values, solve


#: Modes of the singularity and joint-limit rules (module docstring).
ENVELOPES = ("halt", "scale")


@dataclass(frozen=True)
class TwistMappingConfig:
    damping: float = 1e-3  # mu of the DLS solve (mixed m / rad units)
    cond_soft: float = 60.0  # condition number where scaling starts
    cond_hard: float = 150.0  # condition number where the arm halts
    max_joint_speed: float = math.pi  # rad/s, every joint
    limit_margin_rad: float = math.radians(3.0)
    nullspace_gain: float = 0.1  # 1/s, pull of a redundant arm toward its rest posture
    nullspace_speed_fraction: float = 0.05  # cap of |qdot_null| per joint, x max_joint_speed
    # "halt" (rules 2 and 4 halt the arm) or "scale" (the safe envelope: rules 2' and 4').
    envelope: str = "halt"
    singularity_step_rad: float = 0.01  # rule 2': joint step [rad] of the condition estimate
    limit_horizon_s: float = 0.5  # rule 4': time [s] to the margin's edge at the scaled speed

    def __post_init__(self):
        if self.envelope not in ENVELOPES:
            raise ValueError(f"envelope must be one of {ENVELOPES}, got {self.envelope!r}")
        for name in ("damping", "cond_soft", "cond_hard", "max_joint_speed", "limit_margin_rad",
                     "nullspace_gain", "nullspace_speed_fraction", "singularity_step_rad",
                     "limit_horizon_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not 1.0 <= self.cond_soft < self.cond_hard:
            raise ValueError(f"need 1 <= cond_soft < cond_hard, got {self.cond_soft}, {self.cond_hard}")
        if self.max_joint_speed <= 0:
            raise ValueError(f"max_joint_speed must be > 0, got {self.max_joint_speed}")
        for name in ("singularity_step_rad", "limit_horizon_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.nullspace_speed_fraction > 1:
            raise ValueError("nullspace_speed_fraction must be in [0, 1], got "
                             f"{self.nullspace_speed_fraction}")


@dataclass(frozen=True)
class JointCommand:
    qdot: np.ndarray  # (n,) rad/s
    status: Status
    scale: float  # overall factor applied to the DLS solution (1 = as commanded)
    condition: float  # condition number of J


def singularity_scale(condition: float, cfg: TwistMappingConfig) -> float:
    """1 below cond_soft, falling linearly to 0 at cond_hard."""
    if not math.isfinite(condition) or condition >= cfg.cond_hard:
        return 0.0
    if condition <= cfg.cond_soft:
        return 1.0
    return (cfg.cond_hard - condition) / (cfg.cond_hard - cfg.cond_soft)


def nullspace_motion(jacobian: np.ndarray, q: np.ndarray, q_rest: np.ndarray,
                     cfg: TwistMappingConfig) -> np.ndarray:
    """(n,) rad/s: k (q_rest - q) projected onto the null space of the (6, n) Jacobian, capped
    per joint to `nullspace_speed_fraction * max_joint_speed`; zeros when n <= 6."""
    n = jacobian.shape[1]
    if n <= 6 or cfg.nullspace_gain == 0.0 or cfg.nullspace_speed_fraction == 0.0:
        return np.zeros(n)
    # Rows 6.. of V^T span the kernel of a rank-6 J (the caller has ruled out singular J).
    _, _, vt = np.linalg.svd(jacobian, full_matrices=True)
    kernel = vt[6:]
    qdot = kernel.T @ (kernel @ (cfg.nullspace_gain * (np.asarray(q_rest, float) - q)))
    cap = cfg.nullspace_speed_fraction * cfg.max_joint_speed
    peak = float(np.max(np.abs(qdot)))
    if peak > cap:
        qdot *= cap / peak
    return qdot


def condition_number(jacobian: np.ndarray) -> float:
    """sigma_max / sigma_min of a (6, n) Jacobian (inf when it is rank deficient)."""
    sv = singular_values(jacobian)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


def moving_toward_singularity(qdot: np.ndarray, q: np.ndarray, condition: float,
                              jacobian_at: Callable[[np.ndarray], np.ndarray],
                              step_rad: float) -> bool:
    """Rule 2': does the joint motion qdot (n,) raise the condition number? Compared a joint
    step of `step_rad` [rad] (2-norm) along qdot from q (n,) [rad]; False for qdot = 0."""
    speed = float(np.linalg.norm(qdot))
    if speed == 0.0:
        return False
    ahead = condition_number(jacobian_at(np.asarray(q, float) + (step_rad / speed) * qdot))
    # At a rank-deficient J (inf) every step is "toward" unless it lowers the number.
    return not ahead < condition


def joint_limit_scale(qdot: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      cfg: TwistMappingConfig) -> float:
    """Rule 4': one factor in [0, 1] for the whole qdot (n,) [rad/s] at q (n,) [rad]; 1 unless a
    joint moves toward a limit within reach of `limit_horizon_s`, 0 if one at or inside its
    limit margin moves toward that limit."""
    margin, horizon = cfg.limit_margin_rad, cfg.limit_horizon_s
    factor = 1.0
    for qi, lo, up, vi in zip(np.asarray(q, float).tolist(), np.asarray(lower, float).tolist(),
                              np.asarray(upper, float).tolist(), qdot.tolist()):
        if vi > 0:
            room = up - margin - qi
        elif vi < 0:
            room = qi - (lo + margin)
        else:
            continue
        if room <= 0:
            return 0.0
        factor = min(factor, room / (abs(vi) * horizon))
    return factor


def _map_in_envelope(twist: np.ndarray, jacobian: np.ndarray, q: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray, cfg: TwistMappingConfig, q_rest: np.ndarray | None,
                     condition: float,
                     jacobian_at: Callable[[np.ndarray], np.ndarray] | None) -> JointCommand:
    """Rules 1, 2', 3 and 4' (module docstring): never a halt."""
    n = jacobian.shape[1]
    q = np.asarray(q, float)
    JJt = jacobian @ jacobian.T + _damping_term(cfg.damping)
    qdot = jacobian.T @ solve(JJt, twist)
    if n > 6 and q_rest is not None:
        # A rank-deficient J has no well-defined kernel: the rest pull waits until it has one.
        if math.isfinite(condition):
            qdot = qdot + nullspace_motion(jacobian, q, q_rest, cfg)
    scale = 1.0
    if condition > cfg.cond_soft:
        if jacobian_at is None:
            raise ValueError('envelope "scale" needs jacobian_at (the Jacobian at other joint '
                             "angles) to tell motion toward a singularity from motion away")
        if moving_toward_singularity(qdot, q, condition, jacobian_at, cfg.singularity_step_rad):
            scale = singularity_scale(condition, cfg)
            qdot = qdot * scale
    peak = max(map(abs, qdot.tolist()), default=0.0)
    if peak > cfg.max_joint_speed:
        factor = cfg.max_joint_speed / peak
        qdot = qdot * factor
        scale *= factor
    factor = joint_limit_scale(qdot, q, lower, upper, cfg)
    if factor < 1.0:
        qdot = qdot * factor
        scale *= factor
    return JointCommand(qdot, Status.OK, scale, condition)


def map_twist(twist: np.ndarray, jacobian: np.ndarray, q: np.ndarray, lower: np.ndarray,
              upper: np.ndarray, cfg: TwistMappingConfig,
              q_rest: np.ndarray | None = None,
              jacobian_at: Callable[[np.ndarray], np.ndarray] | None = None) -> JointCommand:
    """Joint velocities (n,) rad/s for a camera twist (6,) m/s, rad/s; see the module docstring
    for the rules. `q_rest`: rest posture of a redundant arm (n > 6); ignored for n <= 6.
    `jacobian_at(q) -> (6, n)`: the Jacobian at other joint angles, needed by envelope
    "scale" near a singularity (rule 2'); unused by "halt"."""
    n = jacobian.shape[1]
    twist = np.asarray(twist, dtype=float)
    if twist.shape != (6,) or not all(map(math.isfinite, twist.tolist())):
        return JointCommand(np.zeros(n), Status.INVALID_COMMAND, 0.0, float("nan"))
    sv = singular_values(jacobian)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    if cfg.envelope == "scale":
        return _map_in_envelope(twist, jacobian, q, lower, upper, cfg, q_rest, condition,
                                jacobian_at)
    scale = singularity_scale(condition, cfg)
    if scale == 0.0:
        return JointCommand(np.zeros(n), Status.SINGULARITY_HALT, 0.0, condition)
    JJt = jacobian @ jacobian.T + _damping_term(cfg.damping)
    qdot = scale * (jacobian.T @ solve(JJt, twist))
    if n > 6 and q_rest is not None:
        qdot = qdot + scale * nullspace_motion(jacobian, np.asarray(q, float), q_rest, cfg)
    # The checks below on Python floats: the same comparisons and sums as numpy's on (n,)
    # arrays, without a dozen array calls per mapping (the loop maps 5 times an iteration).
    peak = max(map(abs, qdot.tolist()))
    if peak > cfg.max_joint_speed:
        factor = cfg.max_joint_speed / peak
        qdot *= factor
        scale *= factor
    margin = cfg.limit_margin_rad
    for qi, lo, up, vi in zip(np.asarray(q, float).tolist(), np.asarray(lower, float).tolist(),
                              np.asarray(upper, float).tolist(), qdot.tolist()):
        if (qi <= lo + margin and vi < 0) or (qi >= up - margin and vi > 0):
            return JointCommand(np.zeros(n), Status.JOINT_LIMIT_HALT, 0.0, condition)
    return JointCommand(qdot, Status.OK, scale, condition)


@functools.lru_cache(maxsize=8)
def _damping_term(damping: float) -> np.ndarray:
    """``damping**2 * I6`` of the DLS solve, built once per damping (read-only)."""
    term = damping**2 * np.eye(6)
    term.setflags(write=False)
    return term
