"""Training recipes of the learned controllers (issue 24.4): `vsrl train --recipe NAME
[--steps N] [--seed S] [--out DIR] [--quiet]`.

A recipe is everything a shipped policy was trained with: the controller section of its
policy file (``vsrl.rl.learned``: kind, base IBVS, correction bounds, fallback), the task and
overrides (the free camera, exact features, 0.25 px pixel noise), the starts (boxes around both
paper starts), the step budget, the algorithm and its hyperparameters. Training runs
Stable-Baselines3 PPO on a DummyVecEnv of :class:`vsrl.rl.learned.LearnedServoEnv`, one torch
thread. Outputs in ``--out`` (default ``logs/train/recipes/NAME-<timestamp>``): ``policy.json``
+ ``policy.pt`` (``vsrl.rl.policy_file``, with the command, seed, steps, wall time and commit
in ``training``), ``episodes.csv`` and ``curves.png``.

Recipes (:data:`RECIPES`):

* ``residual``: PPO on a correction of the ViSP-style adaptive IBVS of the controller bench
  (lambda 0.04 near the goal, 0.008 far; IBVS only with all four points in view, the centring
  fallback before), bounded to 1 cm/s and 2 deg/s per axis, fading out within 60-20 px of s*;
* ``residual_learned_fallback``: the same, but while IBVS has no command the correction alone
  drives (rotation up to 5 deg/s per axis): the policy learns to bring the points into view;
* ``gain``: PPO on IBVS's per-iteration gain, log-uniform in [0.005, 0.04] (up to the adaptive
  gain's lambda_0: the 0.1 of a first version, fine on the free camera, made the UR5 halt at a
  singularity or joint limit within 1-8 iterations from every bench start), same fallback;
* ``gain_arm``: the same trained on the UR5 (the free camera's policy loses the points on the
  arm from the Table 2 starts);
* ``end_to_end``: PPO on the twist itself (5 cm/s, 10 deg/s per axis), success only when
  still, gamma 0.9.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime as _dt
import math
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
BASE_TASK = "tasks/6_1_1_ideal_qlearning.toml"
#: Section 6's starts (paper frame o): position [m], roll/pitch/yaw [deg].
PAPER_STARTS = (((0.688, -0.7, -0.5), (5.0, -5.0, 5.0)), ((0.6, -0.41, -0.5), (5.0, 40.0, -5.0)))
#: The free camera, the four points' exact projection with 0.25 px noise, IBVS's settings of the
#: bench (the base's own gain is the policy file's).
TRAIN_OVERRIDES = ('scene.plant="free"', 'features.source="exact"', "disturbances.noise_sigma_px=0.25",
                   "controller.tolerance_px=1.0", 'controller.kind="ibvs"')
#: The controller bench's adaptive IBVS (ibvs_adaptive), needing all four points.
ADAPTIVE_IBVS = {"lam": 0.008, "interaction": "current", "max_linear": 0.25, "max_angular_deg": 30.0,
                 "min_points": 4, "adaptive": [0.04, 0.008, 0.0001], "translation_only": False}
FALLBACK = {"max_linear": 0.01, "max_angular_deg": 2.0, "fade_px": [20.0, 60.0], "fallback": "centre",
            "centre_gain": 0.1}


@dataclass(frozen=True)
class Recipe:
    """One learned controller's training (module docstring)."""

    spec: dict
    steps: int
    max_steps: int = 400
    box: tuple[float, float] = (0.08, 8.0)
    n_envs: int = 8
    hyperparameters: dict = field(default_factory=dict)
    #: "free" (the free camera) or "arm" (the UR5: its twist mapping's halts and the motions near
    #: a singularity the free camera does not have).
    plant: str = "free"

    @property
    def overrides(self) -> tuple[str, ...]:
        return TRAIN_OVERRIDES if self.plant == "free" else \
            tuple(o for o in TRAIN_OVERRIDES if not o.startswith("scene.plant")) + (f'scene.plant="{self.plant}"',)


def _ppo(gamma: float, log_std: float, **kw) -> dict:
    return dict(learning_rate=3e-4, n_steps=256, batch_size=256, n_epochs=5, gamma=gamma,
                gae_lambda=0.9, clip_range=0.2, ent_coef=0.0,
                policy_kwargs=dict(net_arch=[64, 64], log_std_init=log_std), **kw)


RECIPES: dict[str, Recipe] = {
    "residual": Recipe({"kind": "residual", "ibvs": ADAPTIVE_IBVS, "residual": FALLBACK},
                       steps=200_000, hyperparameters=_ppo(0.95, -1.6)),
    "residual_learned_fallback": Recipe(
        {"kind": "residual", "ibvs": ADAPTIVE_IBVS,
         "residual": dict(FALLBACK, fallback="policy", fallback_max_angular_deg=5.0)},
        steps=200_000, hyperparameters=_ppo(0.95, -1.0)),
    "gain": Recipe({"kind": "gain", "ibvs": ADAPTIVE_IBVS, "residual": FALLBACK,
                    "lam_range": [0.005, 0.04]}, steps=100_000, hyperparameters=_ppo(0.95, -0.5)),
    # The same on the UR5: the free-camera gain policy picks 0.04 from the first iteration, and
    # from the Table 2 starts the arm, near a singularity, then loses every point in one step.
    "gain_arm": Recipe({"kind": "gain", "ibvs": ADAPTIVE_IBVS, "residual": FALLBACK,
                        "lam_range": [0.005, 0.04]}, steps=100_000, hyperparameters=_ppo(0.95, -0.5),
                       plant="arm"),
    "end_to_end": Recipe({"kind": "end_to_end", "bounds": [0.05] * 3 + [math.radians(10.0)] * 3},
                         steps=300_000, hyperparameters=_ppo(0.9, -0.5)),
}


def make_env(recipe: Recipe, n_envs: int | None = None, seed: int = 0):
    """The recipe's training vector environment (SB3 DummyVecEnv + VecMonitor)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from .learned import LearnedServoEnv

    def factory():
        return LearnedServoEnv(recipe.spec, BASE_TASK, recipe.overrides, starts=PAPER_STARTS,
                               box=recipe.box, max_steps=recipe.max_steps)

    venv = VecMonitor(DummyVecEnv([factory] * (n_envs or recipe.n_envs)), info_keywords=("is_success", "status"))
    venv.seed(seed)
    return venv


class _Episodes:
    """SB3 callback collecting finished episodes (step, return, length, status, success)."""

    @staticmethod
    def make(total: int, quiet: bool, minutes: float | None = None):
        from stable_baselines3.common.callbacks import BaseCallback

        class Episodes(BaseCallback):
            def __init__(self):
                super().__init__()
                self.episodes: list[dict] = []
                self.next_print = total // 20
                self.deadline = None if minutes is None else time.perf_counter() + 60.0 * minutes
                self.stopped_early = False

            def _on_step(self) -> bool:
                for info in self.locals.get("infos", []):
                    ep = info.get("episode")
                    if ep is not None:
                        self.episodes.append({"step": self.num_timesteps, "return": round(float(ep["r"]), 4),
                                              "length": int(ep["l"]), "status": info.get("status", ""),
                                              "success": bool(info.get("is_success", False))})
                if not quiet and self.num_timesteps >= self.next_print and self.episodes:
                    recent = self.episodes[-50:]
                    print(f"{self.num_timesteps:>8} steps  return {sum(e['return'] for e in recent) / len(recent):6.2f}"
                          f"  success {sum(e['success'] for e in recent)}/{len(recent)}"
                          f"  length {sum(e['length'] for e in recent) / len(recent):5.0f}", flush=True)
                    self.next_print += max(1, total // 20)
                if self.deadline is not None and time.perf_counter() > self.deadline:
                    self.stopped_early = True
                    return False  # the wall-clock budget is spent: keep the policy so far
                return True

        return Episodes()


def train(name: str, *, steps: int | None = None, seed: int = 0, n_envs: int | None = None, quiet: bool = True,
          minutes: float | None = None, episode_steps: int | None = None):
    """Train recipe ``name`` for ``steps`` (or until ``minutes`` of wall clock are spent);
    (model, episodes, wall time [s], steps)."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)  # tiny MLPs: threads only contend
    recipe = RECIPES[name]
    if episode_steps is not None:
        recipe = dataclasses.replace(recipe, max_steps=int(episode_steps))
    steps = recipe.steps if steps is None else int(steps)
    env = make_env(recipe, n_envs, seed)
    hp = dict(recipe.hyperparameters)
    if n_envs is not None and n_envs * hp["n_steps"] < hp["batch_size"]:
        hp["batch_size"] = n_envs * hp["n_steps"]
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **hp)
    callback = _Episodes.make(steps, quiet, minutes)
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=steps, callback=callback)
    finally:
        env.close()
    return model, callback.episodes, time.perf_counter() - t0, model.num_timesteps


def zero_model(name: str, seed: int = 0):
    """An untrained PPO model of recipe ``name`` whose deterministic action is exactly 0: the
    base controller alone (the residual's ablation: IBVS and its fallback, no correction)."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    recipe = RECIPES[name]
    env = make_env(recipe, 1, seed)
    hp = dict(recipe.hyperparameters, batch_size=recipe.hyperparameters["n_steps"])
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **hp)
    env.close()
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
    return model


def write_episodes(path: Path, episodes: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["step", "return", "length", "status", "success"])
        w.writeheader()
        w.writerows(episodes)


def plot_curves(path: Path, episodes: list[dict], title: str) -> None:
    """Episode return, success rate and length over training steps (100-episode means)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    steps = np.array([e["step"] for e in episodes])
    for ax, key, label in ((axes[0], "return", "episode return"), (axes[1], "success", "success rate"),
                           (axes[2], "length", "episode length [iterations]")):
        y = np.array([float(e[key]) for e in episodes])
        if key != "success":
            ax.plot(steps, y, ".", alpha=0.2, ms=2, label="episodes")
        w = min(100, len(y))
        if w >= 1:
            ax.plot(steps[w - 1:], np.convolve(y, np.ones(w) / w, mode="valid"), "-", label=f"mean of {w}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[0].set_title(title)
    axes[2].set_xlabel("training step")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def save(out: Path, name: str, model, episodes, wall: float, steps: int, seed: int, command: str,
         commit: str | None = None, machine_at_start: str | None = None,
         episode_steps: int | None = None) -> Path:
    """Write the policy (with its training facts), the episode log and the curves into ``out``;
    ``commit`` and ``machine_at_start``: the code and machine the training started with."""
    from vsrl.util.provenance import git_commit, machine

    from . import policy_file

    recipe = RECIPES[name]
    out.mkdir(parents=True, exist_ok=True)
    facts = {"env": {"observation": recipe.spec["kind"], "action": recipe.spec["kind"],
                     "max_steps": episode_steps or recipe.max_steps},
             "controller": recipe.spec,
             "task": {"name": "learned_" + name, "file": BASE_TASK, "overrides": list(recipe.overrides),
                      "starts": [list(map(list, s)) for s in PAPER_STARTS], "box": list(recipe.box)},
             "training": {"recipe": name, "command": command, "seed": seed, "steps": steps,
                          "wall_time_s": round(wall, 1), "episodes": len(episodes),
                          "successes_last_100": sum(e["success"] for e in episodes[-100:]),
                          "commit": commit or git_commit(), "machine_at_start": machine_at_start,
                          "machine_at_end": machine(),
                          "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                          "algorithm": "ppo", "hyperparameters": _jsonable(recipe.hyperparameters)}}
    path = policy_file.save(out / "policy.json", model, "ppo", facts)
    write_episodes(out / "episodes.csv", episodes)
    if episodes:
        plot_curves(out / "curves.png", episodes, f"PPO, learned controller {name!r} "
                    f"({'free camera' if recipe.plant == 'free' else 'UR5 arm'})")
    return path


def ship(folder: Path, name: str) -> Path:
    """Copy a training folder's policy to ``policies/NAME.json`` + ``.pt`` and its episode log
    and curves to ``docs/bench/learned_NAME_episodes.csv`` / ``_curves.png``; the JSON's path."""
    import json
    import shutil

    from vsrl.util.atomic_files import write_text_atomic

    folder = Path(folder)
    desc = json.loads((folder / "policy.json").read_text())
    shutil.copyfile(folder / desc["weights"], REPO_ROOT / "policies" / f"{name}.pt")
    desc["weights"] = f"{name}.pt"
    target = REPO_ROOT / "policies" / f"{name}.json"
    write_text_atomic(target, json.dumps(desc, indent=2))
    for src, dst in (("episodes.csv", "episodes.csv"), ("curves.png", "curves.png")):
        if (folder / "curves.png").is_file():  # written when training had episodes
            shutil.copyfile(folder / src, REPO_ROOT / "docs" / "bench" / f"learned_{name}_{dst}")
    return target


def _jsonable(d):
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_jsonable(v) for v in d]
    return d if isinstance(d, (int, float, str, bool, type(None))) else repr(d)


def parse_args(argv):
    p = argparse.ArgumentParser(prog="vsrl train --recipe", description=__doc__.split("\n\n")[0])
    p.add_argument("--recipe", required=True, choices=sorted(RECIPES))
    p.add_argument("--steps", type=int, help="training steps (default: the recipe's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", type=int, help="parallel environments (default: the recipe's)")
    p.add_argument("--episode-steps", type=int, help="step budget of an episode (default: the recipe's)")
    p.add_argument("--minutes", type=float, help="wall-clock budget: stop training when it is spent")
    p.add_argument("--out", type=Path)
    p.add_argument("--zero", action="store_true",
                   help="no training: a policy whose action is 0 (the base controller alone)")
    p.add_argument("--ship", metavar="NAME", help="also copy the policy to policies/NAME.json and its "
                   "curves to docs/bench/learned_NAME_*")
    p.add_argument("--quiet", action="store_true")
    return p.parse_args(argv)


def main(argv, prog: str = "python -m vsrl.rl.recipes") -> int:
    """``vsrl train --recipe NAME ...`` (dispatched by ``vsrl.rl.training``); exit code."""
    args = parse_args(argv)
    if args.steps is not None and args.steps < 1:
        print(f"error: --steps = {args.steps}: must be >= 1", file=sys.stderr)
        return 2
    out = args.out or (REPO_ROOT / "logs" / "train" / "recipes" /
                       f"{args.recipe}-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}")
    from vsrl.util.provenance import git_commit, machine

    command = prog + " " + " ".join(shlex.quote(a) for a in argv)
    commit, at_start = git_commit(), machine()
    if args.zero:
        model, episodes, wall, steps = zero_model(args.recipe, args.seed), [], 0.0, 0
    else:
        model, episodes, wall, steps = train(args.recipe, steps=args.steps, seed=args.seed, n_envs=args.envs,
                                             quiet=args.quiet, minutes=args.minutes,
                                             episode_steps=args.episode_steps)
    path = save(out, args.recipe, model, episodes, wall, steps, args.seed, command, commit, at_start,
                args.episode_steps)
    if args.ship:
        path = ship(out, args.ship)
    if not args.quiet:
        print(f"{args.recipe}: {steps} steps in {wall:.0f} s, {len(episodes)} episodes; policy {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
