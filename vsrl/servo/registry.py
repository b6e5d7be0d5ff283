"""The registry of controller kinds: `controller.kind` in a task config -> how to build it.

A new controller is one pure module in ``vsrl.control`` (the controller class, implementing
``vsrl.control.Controller``), a builder ``(cfg, context) -> Built`` (``vsrl.servo.builders``) and one entry in
:data:`KINDS`. The config's allowed kinds come from this table, so the schema, the CLI and
the sweeps learn of a new kind from its entry alone. Builders are named as
``"module:function"`` and imported on first use, so reading a config stays cheap.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from vsrl.servo.errors import ConfigError


@dataclass(frozen=True)
class ControllerContext:
    """What a builder may use besides the config: the task's geometry as the servo
    environment measured it (``vsrl.servo.env.ServoEnv.controller_context``).

    Attributes:
        intrinsics: the camera model the controller believes (calibration error applied).
        uv_desired: (N, 2) desired pixels s* [px]; Z_desired: (N,) their depths [m].
        points_o: (N, 3) the target's points in the paper's world frame o [m] (the object
            model a pose estimate, e.g. PnP, needs).
        grid, area1, area2: the NN-RL grid world and the paper's areas of interest.
        seed: the run's seed; a builder draws its randomness from child 1 of
            ``SeedSequence(seed)`` (child 0 is the environment's).
        rehearse: run a learning controller's warm start (False when a checkpoint is resumed).
        source: the task file the config came from ("<config>" if none): relative paths in
            the config (e.g. controller.policy) resolve against its folder.
    """

    intrinsics: Any
    uv_desired: np.ndarray
    Z_desired: np.ndarray
    points_o: np.ndarray
    grid: Any
    area1: Any
    area2: Any
    seed: int
    rehearse: bool = True
    source: str = "<config>"

    def controller_rng(self) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(self.seed).spawn(2)[1])


@dataclass(frozen=True)
class Built:
    """A built controller and what its build reports for the summary (e.g. the warm start)."""

    controller: Any
    notes: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ControllerKind:
    """One registry entry.

    Attributes:
        kind: the `controller.kind` value.
        builder: ``"module:function"``; the function takes (TaskConfig, ControllerContext)
            and returns :class:`Built`.
        label: the controller's name in summaries and sweep records, from the config.
        description: one line for error messages and docs.
        two_step: the controller switches between an NN-RL step and IBVS on the RL areas
            (the hybrid, Fig 3): only then are ``rl.area1_cells`` / ``rl.area2_cells``
            checked against the grid, and the run's summary table shows the RL-active
            fraction and where step 1 ended.
    """

    kind: str
    builder: str
    label: Callable[[Any], str]
    description: str
    two_step: bool = False

    def build(self, cfg, context: ControllerContext) -> Built:
        module, name = self.builder.split(":")
        try:
            return getattr(importlib.import_module(module), name)(cfg, context)
        except ModuleNotFoundError as missing:  # `make run` installs the core only
            if missing.name not in ("gymnasium", "stable_baselines3"):
                raise
            raise ConfigError(f"needs the rl extra ({missing.name} is not installed): "
                              "pip install -e '.[rl]'", context.source, "controller.kind",
                              self.kind) from None


KINDS: dict[str, ControllerKind] = {
    entry.kind: entry
    for entry in (
        ControllerKind("hybrid", "vsrl.servo.builders:hybrid",
                       lambda cfg: f"hybrid_{cfg.rl.algorithm}",
                       "the paper's two-step NN-RL / IBVS controller (Fig 3)", two_step=True),
        ControllerKind("ibvs", "vsrl.servo.builders:ibvs", lambda cfg: "ibvs",
                       "classic image-based visual servoing (Eq 5)"),
        ControllerKind("policy", "vsrl.rl.policy_controller:from_task", lambda cfg: "policy",
                       "a trained deep-RL policy (vsrl.train) named by controller.policy"),
        ControllerKind("pbvs", "vsrl.servo.builders:pbvs", lambda cfg: "pbvs",
                       "position-based visual servoing on the PnP pose, straight-line variant"),
    )
}


def names() -> tuple[str, ...]:
    return tuple(KINDS)


def get(kind: str) -> ControllerKind:
    try:
        return KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown controller kind {kind!r}; known: {', '.join(KINDS)}") from None


def label(cfg) -> str:
    """Name of the configured controller in summaries ("ibvs", "hybrid_q_learning", ...)."""
    return get(cfg.controller.kind).label(cfg)


def build(cfg, context: ControllerContext) -> Built:
    return get(cfg.controller.kind).build(cfg, context)
