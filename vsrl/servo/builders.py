"""Builders of the registered controllers (``vsrl.servo.registry``): a task config and the
environment's :class:`~vsrl.servo.registry.ControllerContext` in, a :class:`Built` out.

They live here, above the pure controllers of ``vsrl.control``, because they read the task
config; the controllers themselves never see it. The config's sections are the controllers'
own settings dataclasses (``cfg.ibvs`` is an ``IBVSConfig``, ``cfg.rl.agent`` an
``AgentConfig``, ...), so a builder hands them over as they are."""

from __future__ import annotations

import dataclasses

import numpy as np

from vsrl.control.hybrid import HybridController
from vsrl.control.ibvs import IBVS
from vsrl.control.nnrl import NNRLController
from vsrl.control.pbvs import PBVS
from vsrl.servo.registry import Built


def ibvs(cfg, context):
    """Registry builder (``vsrl.servo.registry``): IBVS alone, the paper's baseline."""
    return Built(IBVS(cfg.ibvs, context.intrinsics, context.uv_desired, context.Z_desired))


def pbvs(cfg, context):
    """Registry builder (``vsrl.servo.registry``): PBVS with the [ibvs] gain and saturation, the
    controller's intrinsics, and the object model scaled by ``depth.factor``."""
    return Built(PBVS(cfg.ibvs, context.intrinsics, context.uv_desired, context.points_o,
                      object_scale=cfg.depth.factor, pnp_method=_pnp_method(cfg)))


def _pnp_method(cfg):
    """The PnP flag of the scene's target: IPPE_SQUARE on a tag's corners (vsrl.vision.tag),
    None (pose_from_points' own choice) otherwise."""
    if cfg.scene.tag is None:
        return None
    from vsrl.vision.tag import PNP_METHOD

    return PNP_METHOD


def hybrid(cfg, context):
    """Registry builder (``vsrl.servo.registry``): the hybrid with its NN-RL agent, warmed up on
    the grid world unless ``context.rehearse`` is False (a resumed run loads its network)."""
    import torch

    from vsrl.control.agents import NNQLearning, NNSarsa
    from vsrl.control.database import SampleDatabase
    from vsrl.control.qnet import QNetwork
    from vsrl.control.rehearsal import rehearse

    rl, grid = cfg.rl, context.grid
    rng = context.controller_rng()
    torch_gen = torch.Generator().manual_seed(context.seed)
    ibvs = IBVS(cfg.ibvs, context.intrinsics, context.uv_desired, context.Z_desired)
    actions = rl.action_set
    qnet = QNetwork(grid.shape, actions.n, rl.network, torch_gen)
    db = rl.database
    database = SampleDatabase(db.capacity, db.threshold, *db.weights, grid_shape=grid.shape,
                              n_actions=actions.n)
    agent_cls = NNQLearning if rl.algorithm == "q_learning" else NNSarsa
    agent = agent_cls(qnet, database, rl.agent, rng)
    nnrl = NNRLController(agent, grid, context.area1, actions, rl.nnrl, uv_desired=context.uv_desired)
    # Rehearse toward the smaller area: it is nested in the other, so its policy serves both.
    area1, area2 = context.area1, context.area2
    smaller = min((area1, area2), key=lambda a: a.size_cells[0] * a.size_cells[1])
    tracked = context.uv_desired[rl.nnrl.tracked_index]
    # Linear actions' image motion is predicted at the desired depth; no episodes on resume.
    warm_start = dataclasses.replace(rl.rehearsal, depth_m=float(np.mean(context.Z_desired)),
                                     episodes=rl.rehearsal.episodes if context.rehearse else 0)
    notes = rehearse(nnrl, smaller, tracked, context.intrinsics, warm_start, rng)
    return Built(HybridController(nnrl, ibvs, area1, area2, cfg.controller.hybrid), notes)
