"""Rehearsal: a warm start of the NN-RL agent on the grid world before the real servo.

Online NN-RL from random weights needs many cell crossings before its greedy action depends on
the action at all: every sample of the one action tried so far lowers Q for all four actions
alike (the action is a single scaled input), so the agent keeps pushing the feature the wrong
way until the points leave the image (measured from the Table 1 start on the arm: target lost
within 140 iterations; on a grid-world replica, 3 of 6 seeds never reached area 1). A real robot would first be taught in a safe setting; here
the agent rehearses on the grid world itself: the state (the tracked feature's cell) moves one
cell per action, in the direction the action's twist moves that feature in the image (the
interaction matrix of Eq 12 at the feature's desired pixel), rewards are Eq 18's, samples enter
the same database (Eq 17) and the network trains on it after every step, exactly as online.
The real servo then starts from this network and database and keeps learning online.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsrl.vision import Intrinsics, pixel_interaction_matrix

from vsrl import checks as _checks
from .database import Sample
from .gridworld import Area, Cell
from .nnrl import NNRLController
from .reward import reward


@dataclass(frozen=True)
class RehearsalConfig:
    """Attributes:
        episodes: rehearsal episodes (0 disables the warm start).
        max_steps: cell moves per episode at most.
        depth_m: depth used to predict the image motion of linear actions [m].
    """

    episodes: int = 20
    max_steps: int = 60
    depth_m: float = 0.5

    def __post_init__(self) -> None:
        _checks.integer("episodes", self.episodes, 0)
        _checks.integer("max_steps", self.max_steps, 1)
        _checks.positive("depth_m", self.depth_m)


def cell_moves(nnrl: NNRLController, uv: np.ndarray, intrinsics: Intrinsics, depth_m: float) -> np.ndarray:
    """(n_actions, 2) integer cell steps (dcol, drow) of each action for a feature at pixel uv:
    the sign of the dominant component of the image velocity L(uv) @ twist."""
    L = pixel_interaction_matrix(np.asarray(uv, float)[None, :], np.array([depth_m]), intrinsics)
    moves = np.zeros((nnrl.actions.n, 2), dtype=int)
    for a in range(nnrl.actions.n):
        flow = L @ nnrl.actions.twist(a)
        k = int(np.argmax(np.abs(flow)))
        moves[a, k] = int(np.sign(flow[k]))
    return moves


def rehearse(nnrl: NNRLController, area: Area, uv_desired_tracked: np.ndarray,
             intrinsics: Intrinsics, config: RehearsalConfig, rng: np.random.Generator) -> dict:
    """Train `nnrl`'s agent on the grid world toward `area`; returns counts for the summary."""
    agent, grid = nnrl.agent, nnrl.grid
    moves = cell_moves(nnrl, uv_desired_tracked, intrinsics, config.depth_m)
    reached = steps = 0
    for _ in range(config.episodes):
        cell: Cell = (int(rng.integers(grid.ncols)), int(rng.integers(grid.nrows)))
        if area.contains(cell):
            continue
        action = agent.select_action(cell, True)
        for _ in range(config.max_steps):
            dc, dr = moves[action]
            new = (int(np.clip(cell[0] + dc, 0, grid.ncols - 1)), int(np.clip(cell[1] + dr, 0, grid.nrows - 1)))
            terminal = area.contains(new)
            a_next = -1 if terminal else agent.select_action(new, True)
            agent.observe(Sample(cell, action, reward(cell, new, area, nnrl.config.reward), new,
                                 a_next, terminal))
            agent.train()
            steps += 1
            cell, action = new, a_next
            if terminal:
                reached += 1
                break
    return {"rehearsal_episodes": config.episodes, "rehearsal_reached": reached,
            "rehearsal_steps": steps, "database_size": len(agent.database)}
