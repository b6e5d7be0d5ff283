"""Trained policies on disk: a JSON description and a torch state dict, and the plain-torch
network that runs them.

A policy is two files side by side: ``NAME.json`` (what it is: algorithm, the environment
keywords it was trained with, network architecture, task, observation and action spaces) and
``NAME.pt`` (the network's tensors only, a ``torch.save`` of a state dict, read with
``torch.load(weights_only=True)``: no pickled code runs). Stable-Baselines3's own zip format
is never loaded - it unpickles arbitrary objects.

The network is the part of SB3's policy that picks the deterministic action, rebuilt as one
``torch.nn.Sequential`` MLP (Linear, activation, ..., Linear) on the flattened observation
(SB3's FlattenExtractor, no normalisation for vector observations):

* DQN: ``q_net.q_net`` -> Q-values (n,); action = argmax Q;
* PPO: ``mlp_extractor.policy_net`` + ``action_net`` -> the Gaussian's mean (6,); action = the
  mean clipped to the action space (what ``predict(deterministic=True)`` returns);
* SAC: ``actor.latent_pi`` + ``actor.mu`` -> tanh -> the action space's bounds.

What the network drives is the description's optional ``controller`` section (issue 24.4):
absent for the policies of ``vsrl.train`` (the network's action is the environment's action,
``env.action``: a discrete NN-RL action or a twist); otherwise ``{"kind": K, ...}`` with K one
of ``CONTROLLER_KINDS`` and the settings that kind is built with (``vsrl.rl.learned.build``):

* ``"residual"``: ``ibvs`` (the base IBVS's gain and bounds, ``learned.describe_ibvs``) and
  ``residual`` (correction bounds, fade, fallback: ``ResidualSettings.describe``);
* ``"gain"``: ``ibvs``, ``residual`` (its fallback) and ``lam_range`` (the gains the action spans);
* ``"end_to_end"``: ``bounds`` (6,), the twist per unit action [m/s x 3, rad/s x 3].

Both files are written atomically (temporary file, fsync, rename), weights first, so a reader
never finds a description whose weights are half written. Any problem reading one raises
:class:`PolicyError` naming the file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

FORMAT = "vsrl-policy"
VERSION = 1
ALGORITHMS = ("dqn", "ppo", "sac")
#: The head of each algorithm's network: what its output means.
HEADS = {"dqn": "q_values", "ppo": "mean", "sac": "tanh_mean"}
ACTIVATIONS = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}
#: Kinds of the optional ``controller`` section (module docstring).
CONTROLLER_KINDS = ("residual", "gain", "end_to_end")
#: The keys each kind's section must carry.
CONTROLLER_KEYS = {"residual": ("ibvs", "residual"), "gain": ("ibvs", "residual", "lam_range"),
                   "end_to_end": ("bounds",)}


class PolicyError(ValueError):
    """A policy file cannot be read or does not describe a runnable policy; names the file."""


# -- the network ---------------------------------------------------------------------------
class PolicyNet(torch.nn.Module):
    """The deterministic action of a saved policy (module docstring).

    Args:
        n_inputs: flattened observation size.
        n_outputs: Q-values (DQN) or action dimensions (PPO, SAC).
        hidden: hidden layer widths, e.g. [64, 64].
        activation: "relu" or "tanh".
        head: "q_values" | "mean" | "tanh_mean".
        low, high: the action space's bounds (Box actions).
    """

    def __init__(self, n_inputs: int, n_outputs: int, hidden: list[int], activation: str,
                 head: str, low=None, high=None):
        super().__init__()
        layers, width = [], int(n_inputs)
        for h in hidden:
            layers += [torch.nn.Linear(width, int(h)), ACTIVATIONS[activation]()]
            width = int(h)
        layers.append(torch.nn.Linear(width, int(n_outputs)))
        self.mlp = torch.nn.Sequential(*layers)
        self.head = head
        self.low = None if low is None else np.asarray(low, dtype=np.float32)
        self.high = None if high is None else np.asarray(high, dtype=np.float32)

    @classmethod
    def from_description(cls, desc: dict) -> "PolicyNet":
        net, obs, act = desc["network"], desc["observation_space"], desc["action_space"]
        n_in = int(np.prod(obs["shape"]))
        n_out = int(act["n"]) if act["type"] == "discrete" else int(np.prod(act["shape"]))
        return cls(n_in, n_out, net["hidden"], net["activation"], net["head"],
                   act.get("low"), act.get("high"))

    def linear_layers(self) -> list[torch.nn.Linear]:
        return [m for m in self.mlp if isinstance(m, torch.nn.Linear)]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x)

    @torch.no_grad()
    def outputs(self, observation: np.ndarray) -> np.ndarray:
        """The raw outputs (Q-values or pre-head action) for one observation."""
        x = torch.as_tensor(np.asarray(observation, dtype=np.float32).reshape(1, -1))
        return self.mlp(x)[0].numpy()

    def act(self, observation: np.ndarray):
        """The deterministic action: an int (DQN) or a float32 array in the bounds."""
        return self.action_of(self.outputs(observation))

    def action_of(self, out: np.ndarray):
        """The deterministic action for the raw outputs ``out`` of :meth:`outputs`."""
        if self.head == "q_values":
            return int(np.argmax(out))
        if self.head == "mean":
            return np.clip(out, self.low, self.high).astype(np.float32)
        # SAC squashes with tanh into [-1, 1], then rescales to the bounds (unscale_action).
        squashed = np.tanh(out)
        return (self.low + 0.5 * (squashed + 1.0) * (self.high - self.low)).astype(np.float32)


# -- from a Stable-Baselines3 model ----------------------------------------------------------
def _sb3_parts(model, algorithm: str) -> tuple[list[torch.nn.Module], type]:
    """SB3's modules of the deterministic action, in order, and their activation class."""
    from stable_baselines3.common.torch_layers import FlattenExtractor

    policy = model.policy
    if algorithm == "dqn":
        extractor, parts, act = policy.q_net.features_extractor, [policy.q_net.q_net], policy.q_net.activation_fn
    elif algorithm == "ppo":
        extractor = policy.pi_features_extractor
        parts, act = [policy.mlp_extractor.policy_net, policy.action_net], policy.activation_fn
    elif algorithm == "sac":
        actor = policy.actor
        if actor.use_sde:
            raise ValueError("SAC with gSDE is not supported (its mean has no tanh head)")
        extractor, parts, act = actor.features_extractor, [actor.latent_pi, actor.mu], actor.activation_fn
    else:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}; got {algorithm!r}")
    if not isinstance(extractor, FlattenExtractor):
        raise ValueError(f"only MLP policies on vector observations can be saved, not "
                         f"{type(extractor).__name__}")
    return parts, act


def describe_sb3(model, algorithm: str) -> tuple[dict, dict]:
    """(network description, state dict of the equivalent :class:`PolicyNet`) of an SB3 model."""
    parts, act_cls = _sb3_parts(model, algorithm)
    linears = [m for part in parts for m in part.modules() if isinstance(m, torch.nn.Linear)]
    activation = next(name for name, cls in ACTIVATIONS.items() if cls is act_cls)
    hidden = [m.out_features for m in linears[:-1]]
    network = {"kind": "mlp", "hidden": hidden, "activation": activation, "head": HEADS[algorithm]}
    obs_space, act_space = model.observation_space, model.action_space
    net = PolicyNet(int(np.prod(obs_space.shape)), linears[-1].out_features, hidden, activation,
                    HEADS[algorithm], getattr(act_space, "low", None), getattr(act_space, "high", None))
    with torch.no_grad():
        for mine, theirs in zip(net.linear_layers(), linears, strict=True):
            mine.weight.copy_(theirs.weight.detach().cpu().float())
            mine.bias.copy_(theirs.bias.detach().cpu().float())
    return network, {k: v.detach().clone().contiguous() for k, v in net.state_dict().items()}


def space_description(space) -> dict:
    """JSON facts of a Gymnasium space (Discrete or Box)."""
    from gymnasium import spaces

    if isinstance(space, spaces.Discrete):
        return {"type": "discrete", "n": int(space.n)}
    if isinstance(space, spaces.Box):
        return {"type": "box", "shape": list(space.shape), "dtype": str(space.dtype),
                "low": np.asarray(space.low, dtype=float).reshape(-1).tolist(),
                "high": np.asarray(space.high, dtype=float).reshape(-1).tolist()}
    raise ValueError(f"unsupported space {space!r}")


# -- files -----------------------------------------------------------------------------------
def jsonable(d):
    """``d`` with every value JSON can hold kept and anything else (a class, a function) as its
    repr: the hyperparameters a policy file records."""
    if isinstance(d, dict):
        return {k: jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [jsonable(v) for v in d]
    return d if isinstance(d, (int, float, str, bool, type(None))) else repr(d)


def weights_path(json_path: str | Path) -> Path:
    return Path(json_path).with_suffix(".pt")


def save(json_path: str | Path, model, algorithm: str, facts: dict) -> Path:
    """Write ``json_path`` and its ``.pt`` for an SB3 ``model`` trained as ``algorithm``.

    ``facts``: the rest of the description (``env`` keywords, ``task``, ``action_map``,
    ``training``), JSON-serialisable. Returns the JSON's path.
    """
    json_path = Path(json_path)
    network, state = describe_sb3(model, algorithm)
    desc = {"format": FORMAT, "version": VERSION, "algorithm": algorithm,
            "weights": weights_path(json_path).name, "network": network,
            "observation_space": space_description(model.observation_space),
            "action_space": space_description(model.action_space), **facts}
    from vsrl.util.atomic_files import atomic_write

    atomic_write(weights_path(json_path), lambda f: torch.save(state, f))
    atomic_write(json_path, lambda f: f.write(json.dumps(desc, indent=2).encode()))
    return json_path


def _check_description(desc, where: str) -> None:
    if not isinstance(desc, dict) or desc.get("format") != FORMAT:
        raise PolicyError(f"{where}: not a vsrl policy description (no format tag {FORMAT!r})")
    if desc.get("version") != VERSION:
        raise PolicyError(f"{where}: policy version {desc.get('version')!r}, this vsrl reads {VERSION}")
    if desc.get("algorithm") not in ALGORITHMS:
        raise PolicyError(f"{where}: algorithm {desc.get('algorithm')!r} is not one of {', '.join(ALGORITHMS)}")
    try:
        net, obs, act, env = desc["network"], desc["observation_space"], desc["action_space"], desc["env"]
        ok = (net["activation"] in ACTIVATIONS and net["head"] == HEADS[desc["algorithm"]]
              and all(isinstance(h, int) and h > 0 for h in net["hidden"])
              and all(isinstance(n, int) and n > 0 for n in obs["shape"])
              and isinstance(env["observation"], str) and isinstance(env["action"], str)
              and isinstance(desc["weights"], str))
        if act["type"] == "discrete":
            ok = ok and isinstance(act["n"], int) and act["n"] > 1 and net["head"] == "q_values"
        else:
            n = int(np.prod(act["shape"]))
            ok = ok and len(act["low"]) == n and len(act["high"]) == n and all(
                math.isfinite(x) for x in act["low"] + act["high"])
    except (KeyError, TypeError, ValueError) as err:
        raise PolicyError(f"{where}: policy description is incomplete or malformed: {err!r}") from None
    if not ok:
        raise PolicyError(f"{where}: policy description is malformed (network, spaces or env keywords)")
    spec = desc.get("controller")
    if spec is not None:
        if not isinstance(spec, dict) or spec.get("kind") not in CONTROLLER_KINDS:
            raise PolicyError(f"{where}: controller section {spec!r} has no kind of "
                              f"{', '.join(CONTROLLER_KINDS)}")
        missing = [k for k in CONTROLLER_KEYS[spec["kind"]] if k not in spec]
        if missing:
            raise PolicyError(f"{where}: a {spec['kind']!r} controller section lacks {', '.join(missing)}")
        if desc["action_space"]["type"] != "box":
            raise PolicyError(f"{where}: a {spec['kind']!r} controller needs a Box action space")


def load(json_path: str | Path) -> tuple[dict, PolicyNet]:
    """(description, network with its weights loaded) of a saved policy; PolicyError naming
    the file for a missing, truncated, corrupt or inconsistent one."""
    json_path = Path(json_path)
    if not json_path.is_file():
        raise PolicyError(f"{json_path}: policy file not found")
    try:
        desc = json.loads(json_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise PolicyError(f"{json_path}: not a readable policy description (JSON): {err}") from None
    _check_description(desc, str(json_path))
    pt = json_path.parent / desc["weights"]
    if not pt.is_file():
        raise PolicyError(f"{pt}: policy weights not found (named by {json_path})")
    from vsrl.servo.checkpoint import load_tensors

    state = load_tensors(pt, PolicyError, "policy weights file")
    net = PolicyNet.from_description(desc)
    mine = net.state_dict()
    if (not isinstance(state, dict) or set(state) != set(mine)
            or any(not isinstance(state[k], torch.Tensor) or state[k].shape != v.shape
                   for k, v in mine.items())):
        raise PolicyError(f"{pt}: weights do not match the network described in {json_path}")
    if not all(torch.isfinite(t).all() for t in state.values()):
        raise PolicyError(f"{pt}: policy weights are not all finite")
    net.load_state_dict({k: v.float() for k, v in state.items()})
    net.eval()
    return desc, net
