"""A trained deep-RL policy (``vsrl.train``) as a controller: ``controller.kind = "policy"``.

The saved network (``vsrl.rl.policy_file``: JSON description + torch state dict, rebuilt in plain
torch) sees each :class:`ServoObservation` encoded exactly as the Gymnasium environment encoded
it in training (``vsrl.rl.observation_encoding``) and its deterministic action (argmax Q for DQN,
the mean action for PPO / SAC) becomes a twist exactly as the environment maps it
(``vsrl.rl.action_encoding.ActionMap``, built from *this* task's config: the paper's action set, or
IBVS's bounds). One decision per control iteration, nothing learnt online (``learner`` None).

A policy file with a ``controller`` section (``vsrl.rl.policy_file``: residual on IBVS, IBVS
gain, end-to-end twist; issue 24.4) is built by ``vsrl.rl.learned.build`` instead, with the
network as its policy and the encodings it was trained with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsrl.control.gridworld import Grid
from vsrl.control.observation import ControlInfo, ControlOutput, ServoObservation

REPO_ROOT = Path(__file__).resolve().parents[2]


class PolicyController:
    """Runs a saved policy network on the servo's observations.

    Args:
        net: ``vsrl.rl.policy_file.PolicyNet`` with its weights.
        observation: the encoding it was trained on ("features" | "grid" | "normalised").
        action_map: ``vsrl.rl.action_encoding.ActionMap`` of the encoding it was trained on.
        uv_desired: (N, 2) s* [px]; grid: the NN-RL grid; tracked_index: the tracked point.
        algorithm: "dqn" | "ppo" | "sac" (diagnostics only).
    """

    learner = None  # nothing learnt online

    def __init__(self, net, observation: str, action_map, uv_desired: np.ndarray, grid: Grid,
                 tracked_index: int, algorithm: str = ""):
        self.net, self.observation, self.action_map = net, observation, action_map
        self.uv_desired = np.array(uv_desired, dtype=float)
        self.grid, self.tracked_index, self.algorithm = grid, int(tracked_index), algorithm

    def reset(self) -> None:
        """Nothing to forget: the policy is a function of the current observation."""

    def encode(self, obs: ServoObservation) -> np.ndarray:
        from vsrl.rl import observation_encoding as observations

        return observations.encode(self.observation, obs, None, self.uv_desired, self.grid,
                                   self.tracked_index)

    def compute(self, obs: ServoObservation) -> ControlOutput:
        """The policy's twist (6,) [m/s, rad/s] for this observation. ``info``: controller
        "policy", step 2, the tracked feature's cell as ``state`` (None with nothing visible),
        the action index for discrete actions (-1 for twists) and, for DQN, the Q-values."""
        from vsrl.rl import observation_encoding as observations

        cell, _ = observations.tracked_cell(obs, self.uv_desired, self.grid, self.tracked_index)
        if obs.converged:
            return ControlOutput.zero(True, "converged", ControlInfo(controller="policy", state=cell))
        out = self.net.outputs(self.encode(obs))  # one forward pass: action and Q-values
        action = self.net.action_of(out)
        discrete = self.action_map.kind == "discrete"
        q = out.astype(float) if self.net.head == "q_values" else None
        info = ControlInfo(controller="policy", step=2, delta=0, state=cell,
                           action=int(action) if discrete else -1, q_values=q)
        return ControlOutput(self.action_map.twist(action), True, "", info)


def resolve(name: str, source: str) -> Path | None:
    """controller.policy: absolute, else relative to the task file's folder, then the
    repository; None if no such file."""
    path = Path(name)
    candidates = [path] if path.is_absolute() else [Path(source).parent / path, REPO_ROOT / path]
    return next((p.resolve() for p in candidates if p.is_file()), None)


def from_task(cfg, context):
    """Registry builder (``vsrl.servo.registry``): the policy named by ``controller.policy``.
    ConfigError (exit 2 from ``vsrl.run``) naming the file for a missing, corrupt or
    mismatched policy."""
    from vsrl.servo.config import ConfigError
    from vsrl.servo.registry import Built
    from vsrl.rl.action_encoding import ActionMap
    from vsrl.rl.observation_encoding import space
    from vsrl.rl.policy_file import PolicyError, load

    key, name = "controller.policy", cfg.controller.policy
    if not name:
        raise ConfigError('controller.kind = "policy" needs a policy file (vsrl.train\'s JSON)',
                          context.source, key, name)
    path = resolve(name, context.source)
    if path is None:
        raise ConfigError("policy file not found (looked beside the task file and in the "
                          "repository)", context.source, key, name)
    try:
        desc, net = load(path)
    except PolicyError as err:
        raise ConfigError(str(err), context.source, key, name) from None
    observation, action = desc["env"]["observation"], desc["env"]["action"]
    spec = desc.get("controller")
    if spec is not None:
        return _learned(spec, desc, net, path, cfg, context)
    if observation not in ("features", "grid", "normalised"):
        raise ConfigError(f"{path}: a policy on {observation!r} observations cannot run in "
                          "vsrl.run (it sees one flat feature vector: features, grid or normalised; "
                          "not images or goal dicts)", context.source, key, name)
    try:
        action_map = ActionMap.from_config(action, cfg)
    except ValueError as err:
        raise ConfigError(f"{path}: {err}", context.source, key, name) from None
    n = len(context.uv_desired)
    want = space(observation, n, cfg.scene.width, cfg.scene.height, cfg.scene.greyscale)
    if tuple(desc["observation_space"]["shape"]) != want.shape or \
            desc["action_space"]["type"] != ("discrete" if action == "discrete" else "box"):
        raise ConfigError(f"{path}: policy spaces {desc['observation_space']['shape']} / "
                          f"{desc['action_space']['type']} do not fit this task's {want.shape} / "
                          f"{action}", context.source, key, name)
    controller = PolicyController(net, observation, action_map, context.uv_desired, context.grid,
                                  cfg.rl.tracked_index, desc["algorithm"])
    return Built(controller, {"policy": str(path), "policy_algorithm": desc["algorithm"],
                              "policy_observation": observation, "policy_action": action})


def _learned(spec: dict, desc: dict, net, path: Path, cfg, context):
    """The controller of a policy file's ``controller`` section (``vsrl.rl.learned``)."""
    from vsrl.servo.config import ConfigError
    from vsrl.servo.registry import Built
    from vsrl.rl import learned

    key, name = "controller.policy", cfg.controller.policy
    n = len(context.uv_desired)
    want = (learned.observation_size(spec["kind"], n),), (learned.action_size(spec["kind"]),)
    have = tuple(desc["observation_space"]["shape"]), tuple(desc["action_space"]["shape"])
    if have != want:
        raise ConfigError(f"{path}: policy spaces {have[0]} / {have[1]} do not fit a "
                          f"{spec['kind']!r} controller on {n} points ({want[0]} / {want[1]})",
                          context.source, key, name)
    try:
        controller = learned.build(spec, cfg, context, policy=net.act)
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{path}: bad {spec['kind']!r} controller section: {err}", context.source,
                          key, name) from None
    return Built(controller, {"policy": str(path), "policy_algorithm": desc["algorithm"],
                              "policy_controller": spec["kind"]})
