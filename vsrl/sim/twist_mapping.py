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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsrl.sim.status import Status


@dataclass(frozen=True)
class TwistMappingConfig:
    damping: float = 1e-3  # mu of the DLS solve (mixed m / rad units)
    cond_soft: float = 60.0  # condition number where scaling starts
    cond_hard: float = 150.0  # condition number where the arm halts
    max_joint_speed: float = math.pi  # rad/s, every joint
    limit_margin_rad: float = math.radians(3.0)

    def __post_init__(self):
        for name in ("damping", "cond_soft", "cond_hard", "max_joint_speed", "limit_margin_rad"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not 1.0 <= self.cond_soft < self.cond_hard:
            raise ValueError(f"need 1 <= cond_soft < cond_hard, got {self.cond_soft}, {self.cond_hard}")
        if self.max_joint_speed <= 0:
            raise ValueError(f"max_joint_speed must be > 0, got {self.max_joint_speed}")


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


def map_twist(twist: np.ndarray, jacobian: np.ndarray, q: np.ndarray, lower: np.ndarray,
              upper: np.ndarray, cfg: TwistMappingConfig) -> JointCommand:
    """Joint velocities for a camera twist; see the module docstring for the rules."""
    n = jacobian.shape[1]
    zero = np.zeros(n)
    twist = np.asarray(twist, dtype=float)
    if twist.shape != (6,) or not np.all(np.isfinite(twist)):
        return JointCommand(zero, Status.INVALID_COMMAND, 0.0, float("nan"))
    sv = np.linalg.svd(jacobian, compute_uv=False)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    scale = singularity_scale(condition, cfg)
    if scale == 0.0:
        return JointCommand(zero, Status.SINGULARITY_HALT, 0.0, condition)
    JJt = jacobian @ jacobian.T + cfg.damping**2 * np.eye(6)
    qdot = scale * (jacobian.T @ np.linalg.solve(JJt, twist))
    peak = float(np.max(np.abs(qdot)))
    if peak > cfg.max_joint_speed:
        factor = cfg.max_joint_speed / peak
        qdot *= factor
        scale *= factor
    toward_lower = (q <= lower + cfg.limit_margin_rad) & (qdot < 0)
    toward_upper = (q >= upper - cfg.limit_margin_rad) & (qdot > 0)
    if np.any(toward_lower | toward_upper):
        return JointCommand(zero, Status.JOINT_LIMIT_HALT, 0.0, condition)
    return JointCommand(qdot, Status.OK, scale, condition)
