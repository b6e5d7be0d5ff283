"""What a controller sees and what it returns.

Controllers are pure: a :class:`ServoObservation` goes in, a :class:`ControlOutput`
comes out. Nothing here knows about the simulator or the recorder.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ServoObservation:
    """Measured image features of one control iteration.

    Attributes:
        uv: shape (N, 2), pixel coordinates (u, v) = (column, row); NaN rows for
            points that are not visible.
        visible: shape (N,), bool.
        depth: shape (N,), estimated depth ``Z_hat`` of each point in the optical
            frame [m]; NaN where unknown.

    Arrays are copied and made read-only so a controller cannot alter the caller's data.
    A point counts as visible only if ``visible`` is set and its ``uv`` is finite.
    """

    uv: np.ndarray
    visible: np.ndarray
    depth: np.ndarray

    def __post_init__(self) -> None:
        uv = np.array(self.uv, dtype=float)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise ValueError(f"uv must have shape (N, 2), got {uv.shape}")
        n = uv.shape[0]
        visible = np.array(self.visible, dtype=bool)
        if visible.shape != (n,):
            raise ValueError(f"visible must have shape ({n},), got {visible.shape}")
        depth = np.array(self.depth, dtype=float)
        if depth.shape != (n,):
            raise ValueError(f"depth must have shape ({n},), got {depth.shape}")
        # A "visible" flag on a NaN coordinate would poison every downstream sum.
        visible &= np.all(np.isfinite(uv), axis=1)
        for name, arr in (("uv", uv), ("visible", visible), ("depth", depth)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_points(self) -> int:
        return int(self.uv.shape[0])

    @property
    def n_visible(self) -> int:
        return int(np.count_nonzero(self.visible))


@dataclass
class ControlOutput:
    """One iteration's command.

    Attributes:
        twist: shape (6,), ``[vx, vy, vz, wx, wy, wz]`` in the optical frame, m/s and
            rad/s, to be applied for one control period ``dt``.
        valid: False when the controller could not compute a command (the twist is
            then zero, and ``reason`` says why).
        reason: short human-readable cause; empty when nothing to report.
        info: per-iteration diagnostics for logging (plain floats, ints, arrays).
    """

    twist: np.ndarray
    valid: bool
    reason: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.twist = np.asarray(self.twist, dtype=float).reshape(6)

    @classmethod
    def zero(cls, valid: bool, reason: str, info: dict | None = None) -> "ControlOutput":
        return cls(np.zeros(6), valid, reason, dict(info or {}))


def error_norm(uv: np.ndarray, uv_desired: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Euclidean norm [px] of ``e = s - s*`` (Eq 1) over the points selected by ``mask``."""
    uv = np.asarray(uv, dtype=float)
    uv_desired = np.asarray(uv_desired, dtype=float)
    if mask is not None:
        uv, uv_desired = uv[mask], uv_desired[mask]
    return float(np.linalg.norm(uv - uv_desired))
