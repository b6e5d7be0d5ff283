"""Status codes a control step reports (the task's `status` observation)."""

from __future__ import annotations

import enum


class Status(enum.IntEnum):
    """Outcome of one control step of the plant."""

    OK = 0
    SINGULARITY_HALT = 1  # Jacobian condition number reached the hard threshold
    JOINT_LIMIT_HALT = 2  # a joint inside its limit margin was commanded further toward the limit
    INVALID_COMMAND = 3  # the twist was not six finite numbers
    PHYSICS_ERROR = 4  # MuJoCo raised a warning (instability, bad accelerations, ...)

    @property
    def label(self) -> str:
        return self.name.lower()
