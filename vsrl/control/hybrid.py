"""The two-step hybrid NN-RL / IBVS controller (paper Section 5, Fig 3).

Step 1 (centring): NN-RL drives the tracked feature until it lies in area 1.
Step 2 (approach): IBVS on all points while the tracked feature lies in area 2 and
the points IBVS needs are visible; NN-RL (towards area 2) otherwise. The controllers
are switched, never blended: while NN-RL is active its single-component action twist
is sent alone. Learning continues online in both steps: the network trains on the
database every iteration, also while IBVS drives. The servo is done when every point
is visible and the error norm is under ``tolerance_px``; the controller then returns
a zero twist. The step never goes back from 2 to 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _checks
from .gridworld import Area
from .ibvs import IBVS
from .nnrl import NNRLController
from .observation import ControlOutput, ServoObservation, error_norm


@dataclass(frozen=True)
class HybridConfig:
    """Attributes:
        tolerance_px: error-norm tolerance [px] that ends the servo (> 0).
        require_all_visible: IBVS only with every point visible (DESIGN.md); if False,
            IBVS runs whenever at least ``ibvs.config.min_points`` are usable.
    """

    tolerance_px: float = 5.0
    require_all_visible: bool = True

    def __post_init__(self) -> None:
        _checks.positive("tolerance_px", self.tolerance_px)
        if not isinstance(self.require_all_visible, bool):
            raise ValueError(f"require_all_visible must be a bool, got {self.require_all_visible!r}")


class HybridController:
    """Fig 3. ``nnrl`` tracks the point ``nnrl.config.tracked_index``.

    Args:
        nnrl: the NN-RL controller (its own area is ignored: area 1/2 are passed in).
        ibvs: the IBVS controller; its ``uv_desired`` defines the error norm.
        area1, area2: areas of interest of steps 1 and 2.
        config: :class:`HybridConfig`.
    """

    def __init__(self, nnrl: NNRLController, ibvs: IBVS, area1: Area, area2: Area,
                 config: HybridConfig = HybridConfig()):
        self.nnrl, self.ibvs, self.area1, self.area2, self.config = nnrl, ibvs, area1, area2, config
        self.step = 1

    @property
    def tracked_index(self) -> int:
        return self.nnrl.config.tracked_index

    def reset(self) -> None:
        """Back to step 1 for a new servo (the learnt network and database are kept)."""
        self.step = 1
        self.nnrl.reset()

    def _ibvs_allowed(self, obs: ServoObservation) -> bool:
        if self.config.require_all_visible:
            return bool(np.all(obs.visible)) and bool(np.all(self.ibvs.usable(obs)))
        return int(np.count_nonzero(self.ibvs.usable(obs))) >= self.ibvs.config.min_points

    def compute(self, obs: ServoObservation) -> ControlOutput:
        """One iteration. ``info`` always holds: controller ("nnrl" | "ibvs" | "none"),
        delta (1 while NN-RL is active, else 0), step (1 | 2), state (col, row) or None,
        action (-1 unless NN-RL), reward (NaN unless a sample completed), q_values
        (n_actions,), error_norm [px] (over all points; NaN unless all visible), done,
        plus ``ibvs`` / ``nnrl`` sub-dicts of the active controller's own info."""
        all_visible = bool(np.all(obs.visible))
        enorm = error_norm(obs.uv, self.ibvs.uv_desired) if all_visible else math.nan
        done = all_visible and enorm < self.config.tolerance_px
        cell = self.nnrl.tracked_cell(obs)
        info = {"controller": "none", "delta": 0, "step": self.step, "state": cell, "action": -1,
                "reward": math.nan, "q_values": np.full(self.nnrl.actions.n, np.nan),
                "error_norm": enorm, "done": done}

        if done:
            info["reward"] = self.nnrl.interrupt(obs, self.area1 if self.step == 1 else self.area2)
            return ControlOutput.zero(True, "done", info)

        if self.step == 1 and cell is not None and self.area1.contains(cell):
            info["reward"] = self.nnrl.interrupt(obs, self.area1)
            self.step = 2
            info["step"] = 2

        use_ibvs = (self.step == 2 and cell is not None and self.area2.contains(cell)
                    and self._ibvs_allowed(obs))
        if use_ibvs:
            r = self.nnrl.interrupt(obs, self.area2)
            if not math.isnan(r):
                info["reward"] = r
            if cell is not None:  # before the pass, which may run in the background
                info["q_values"] = self.nnrl.agent.q_values(cell)
            self.nnrl.train()
            out = self.ibvs.compute(obs)
            info.update(controller="ibvs", ibvs=out.info)
            return ControlOutput(out.twist, out.valid, out.reason, info)

        out = self.nnrl.compute(obs, self.area1 if self.step == 1 else self.area2)
        sub = out.info
        if not math.isnan(sub["reward"]):
            info["reward"] = sub["reward"]
        info.update(controller="nnrl", delta=1, action=sub["action"], q_values=sub["q_values"], nnrl=sub)
        return ControlOutput(out.twist, out.valid, out.reason, info)
