"""Training recipes of the learned controllers (issue 24.4): `vsrl train --recipe NAME
[--steps N] [--seed S] [--out DIR] [--resume RUN_DIR] [--quiet]`.

A recipe is everything a shipped policy was trained with: the controller section of its
policy file (``vsrl.rl.learned``: kind, base IBVS, correction bounds, fallback), the task and
overrides (the free camera, exact features, 0.25 px pixel noise), the starts (boxes around both
paper starts), the step budget, the algorithm and its hyperparameters. Training runs
Stable-Baselines3 PPO on a DummyVecEnv of :class:`vsrl.rl.learned.LearnedServoEnv`, one torch
thread. Outputs in ``--out`` (default ``logs/train/recipes/NAME-<timestamp>``): ``policy.json``
+ ``policy.pt`` (``vsrl.rl.policy_file``, with the command, seed, steps, wall time and commit
in ``training``), ``episodes.csv``, ``curves.png``, ``summary.json`` (status "done",
"interrupted" or "time_limit", steps, wall time, the segments of a resumed run) and ``logs/``,
the resume checkpoint (``vsrl.rl.training_stop``: PPO's policy and optimiser state dicts and
its counters; SB3's own zip is never written or read).

Stopping and resuming, as ``vsrl train``: the first Ctrl-C (SIGINT) or SIGTERM ends the
training at the next step and writes all of the above with the policy so far (the last PPO
update; the steps of the rollout under way are counted but not learnt from), status
"interrupted", exit 3; a second one aborts at once, writing nothing more (exit 3). ``--minutes``
ends it the same way when the wall clock is spent (status "time_limit", exit 0).
``--resume RUN_DIR`` (``--recipe`` may then be left out) continues that run in RUN_DIR (or
``--out``): the weights, optimiser and counters from its ``logs/``, the recipe, seed, envs and
episode length of its policy.json, until ``--steps`` in total (default: the run's own), rounded
up to whole PPO rollouts (n_steps x envs) as an uninterrupted run is; episodes.csv and the curves
carry on. The resumed model and environments are re-seeded with
``training_stop.resume_seed(seed, steps done)``, so a stopped and resumed run is a valid run of
the recipe but not bit-for-bit the uninterrupted one (the rollout under way, the episodes in
progress and the random streams are not carried over).

Exit codes as ``vsrl train``: 0 done, 3 interrupted, 2 bad input (e.g. a run folder without
a checkpoint, the message names it).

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
import json
import math
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
EXIT_OK, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 2, 3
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
    def make(total: int, quiet: bool, minutes: float | None = None, episodes: list[dict] | None = None,
             announce: str | None = None):
        from stable_baselines3.common.callbacks import BaseCallback

        class Episodes(BaseCallback):
            def __init__(self):
                super().__init__()
                self.episodes: list[dict] = list(episodes or [])  # a resumed run's, continued
                self.next_print = total // 20
                self.deadline = None if minutes is None else time.perf_counter() + 60.0 * minutes
                self.stopped_early = False

            def _on_training_start(self):
                if announce:  # once learning runs (tests wait for it before signalling)
                    print(announce.format(step=self.num_timesteps), file=sys.stderr, flush=True)
                while self.next_print <= self.num_timesteps and self.num_timesteps > 0:
                    self.next_print += max(1, total // 20)  # a resumed run: the next print ahead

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


def rollout_steps(recipe: Recipe, n_envs: int | None = None) -> int:
    """Environment steps of one PPO rollout (n_steps x envs): an uninterrupted run of ``steps``
    ends at the first multiple of it >= ``steps`` (SB3 learns in whole rollouts)."""
    return int(recipe.hyperparameters["n_steps"]) * int(n_envs or recipe.n_envs)


def train(name: str, *, steps: int | None = None, seed: int = 0, n_envs: int | None = None, quiet: bool = True,
          minutes: float | None = None, episode_steps: int | None = None, stop=None,
          resume: Path | None = None, episodes: list[dict] | None = None, announce: str | None = None):
    """Train recipe ``name`` for ``steps`` (or until ``minutes`` of wall clock are spent);
    (model, episodes, wall time [s], steps done, True if ``minutes`` ended it).

    ``stop``: a ``training_stop.GracefulStop`` whose request ends the training at the next
    step. ``resume``: a checkpoint folder (``training_stop``) to continue from, to the same
    end as an uninterrupted run (``steps`` rounded up to whole rollouts, :func:`rollout_steps`),
    the model and environments re-seeded with ``resume_seed(seed, steps done)``; ``episodes``:
    the resumed run's episode records, continued; ``announce``: a line printed to stderr when
    learning starts (``{step}``: the step it starts from). ``training_stop.CheckpointError`` for a bad
    checkpoint."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from . import training_stop

    torch.set_num_threads(1)  # tiny MLPs: threads only contend
    recipe = RECIPES[name]
    if episode_steps is not None:
        recipe = dataclasses.replace(recipe, max_steps=int(episode_steps))
    steps = recipe.steps if steps is None else int(steps)
    done = 0 if resume is None else int(training_stop.read_checkpoint_facts(resume)["counters"]["num_timesteps"])
    run_seed = seed if resume is None else training_stop.resume_seed(seed, done)
    env = make_env(recipe, n_envs, run_seed)
    hp = dict(recipe.hyperparameters)
    if n_envs is not None and n_envs * hp["n_steps"] < hp["batch_size"]:
        hp["batch_size"] = n_envs * hp["n_steps"]
    model = PPO("MlpPolicy", env, seed=run_seed, device="cpu", verbose=0, **hp)
    callback = _Episodes.make(steps, quiet, minutes, episodes, announce)
    callbacks = [callback] + ([stop.callback()] if stop is not None else [])
    t0 = time.perf_counter()
    try:
        if resume is None:
            # a fresh run: the very call the shipped policies were trained with
            model.learn(total_timesteps=steps, callback=callbacks if len(callbacks) > 1 else callback)
        else:
            training_stop.load_checkpoint(model, resume)
            rollout = rollout_steps(recipe, n_envs)
            target = -(-steps // rollout) * rollout
            if (target - done) % rollout:
                # rollouts now end at done + k * rollout: end the last one at the target
                class EndAt(BaseCallback):
                    def _on_step(self) -> bool:
                        return self.num_timesteps < target

                callbacks.append(EndAt())
            if target > done:
                # reset_num_timesteps=False: SB3 counts on from the restored counter
                model.learn(total_timesteps=target - done, callback=callbacks, reset_num_timesteps=False)
    finally:
        env.close()
    return model, callback.episodes, time.perf_counter() - t0, model.num_timesteps, callback.stopped_early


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


def curves_title(task_name: str, plant: str, status: str = "done") -> str:
    """The curves' title: the learned controller's task name (policy.json task.name), PPO,
    the plant."""
    return (f"{task_name}: PPO training ({'free camera' if plant == 'free' else 'UR5 arm'})"
            + (" - interrupted" if status == "interrupted" else ""))


def plot_curves(path: Path, episodes: list[dict], title: str) -> None:
    """Episode return, success rate [%] and length over training steps (100-episode means).
    A training step is one control iteration of one environment."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    steps = np.array([e["step"] for e in episodes])
    for ax, key, label in ((axes[0], "return", "episode return\n(sum of rewards)"),
                           (axes[1], "success", "success [%]\n(mean of 100 episodes)"),
                           (axes[2], "length", "episode length\n[iterations]")):
        y = np.array([float(e[key]) for e in episodes])
        if key == "success":
            y = 100.0 * y
        else:
            ax.plot(steps, y, ".", alpha=0.2, ms=2, label="episodes")
        w = min(100, len(y))
        if w >= 1:
            ax.plot(steps[w - 1:], np.convolve(y, np.ones(w) / w, mode="valid"), "-", label=f"mean of {w}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    # From zero, so that 93 % does not look like a collapse, and a little below it, so that a
    # rate of 0 is a line above the axis rather than hidden in it.
    axes[1].set_ylim(-3, 103)
    if episodes and not any(e["success"] for e in episodes):
        axes[1].text(0.5, 0.1, "no episode succeeded (0 %)", transform=axes[1].transAxes,
                     ha="center", fontsize=9)
    if episodes:
        axes[0].legend(loc="lower right", fontsize=8)
    else:
        axes[0].text(0.5, 0.5, "no episode finished yet", transform=axes[0].transAxes, ha="center")
    axes[0].set_title(title)
    axes[2].set_xlabel("training step [control iterations, all environments]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def replot(name: str, root: Path = REPO_ROOT) -> Path:
    """Redraw a shipped controller's curves, ``docs/bench/learned_NAME_curves.png``, from its
    ``docs/bench/learned_NAME_episodes.csv`` and the training facts of ``policies/NAME.json``
    (no training). BadInput when one of them is missing or unreadable."""
    from .training import read_episodes

    desc_path = root / "policies" / f"{name}.json"
    csv_path = root / "docs" / "bench" / f"learned_{name}_episodes.csv"
    try:
        desc = json.loads(desc_path.read_text())
        episodes = read_episodes(csv_path)
        task = desc["task"]
    except (OSError, ValueError, KeyError) as err:
        raise BadInput(f"--replot {name}: needs {desc_path} and {csv_path}: {err}") from None
    plant = "arm" if 'scene.plant="arm"' in task.get("overrides", []) else "free"
    png = root / "docs" / "bench" / f"learned_{name}_curves.png"
    plot_curves(png, episodes, curves_title(task["name"], plant, desc.get("training", {}).get("status", "done")))
    return png


def save(out: Path, name: str, model, episodes, wall: float, steps: int, seed: int, command: str,
         commit: str | None = None, machine_at_start: str | None = None,
         episode_steps: int | None = None, *, status: str = "done", requested_steps: int | None = None,
         n_envs: int | None = None, previous: dict | None = None, segment_command: str | None = None,
         checkpoint: bool = True) -> Path:
    """Write the policy (with its training facts), the episode log, the curves, the summary and
    (``checkpoint``) the resume checkpoint into ``out``; ``commit`` and ``machine_at_start``:
    the code and machine the training started with; ``wall``: this segment's wall time [s];
    ``previous``: the ``training`` facts of the run this one resumed (its wall time and
    segments carry on)."""
    from vsrl.util.atomic_files import write_text_atomic
    from vsrl.util.provenance import git_commit, machine

    from . import policy_file, training_stop

    recipe = RECIPES[name]
    previous = previous or {}
    out.mkdir(parents=True, exist_ok=True)
    requested = int(recipe.steps if requested_steps is None else requested_steps)
    wall_total = float(previous.get("wall_time_s", 0.0)) + wall
    segments = list(previous.get("segments", [])) + [
        {"command": segment_command or command, "steps": [int(previous.get("steps", 0)), int(steps)],
         "wall_time_s": round(wall, 1), "status": status}]
    facts = {"env": {"observation": recipe.spec["kind"], "action": recipe.spec["kind"],
                     "max_steps": episode_steps or recipe.max_steps},
             "controller": recipe.spec,
             "task": {"name": "learned_" + name, "file": BASE_TASK, "overrides": list(recipe.overrides),
                      "starts": [list(map(list, s)) for s in PAPER_STARTS], "box": list(recipe.box)},
             "training": {"recipe": name, "command": command, "seed": seed, "steps": steps,
                          "requested_steps": requested, "status": status,
                          "n_envs": int(n_envs or recipe.n_envs),
                          "wall_time_s": round(wall_total, 1), "episodes": len(episodes),
                          "successes_last_100": sum(e["success"] for e in episodes[-100:]),
                          "commit": commit or git_commit(), "machine_at_start": machine_at_start,
                          "machine_at_end": machine(),
                          "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                          "algorithm": "ppo", "hyperparameters": policy_file.jsonable(recipe.hyperparameters),
                          "segments": segments}}
    path = policy_file.save(out / "policy.json", model, "ppo", facts)
    write_episodes(out / "episodes.csv", episodes)
    if episodes or checkpoint:  # a training run's, even stopped before its first episode ended
        plot_curves(out / "curves.png", episodes, curves_title(facts["task"]["name"], recipe.plant, status))
    if checkpoint:
        training_stop.save_checkpoint(model, out / "logs", {"run": str(out), "recipe": name})
    summary = {"status": status, "recipe": name, "steps": int(steps), "requested_steps": requested,
               "seed": seed, "wall_time_s": round(wall_total, 1), "episodes": len(episodes),
               "command": command, "segments": segments,
               "exit_code": EXIT_INTERRUPTED if status == "interrupted" else EXIT_OK}
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2))
    return path


def ship(folder: Path, name: str) -> Path:
    """Copy a training folder's policy to ``policies/NAME.json`` + ``.pt`` and its episode log
    and curves to ``docs/bench/learned_NAME_episodes.csv`` / ``_curves.png``; the JSON's path."""
    import shutil

    from vsrl.util.atomic_files import write_text_atomic

    folder = Path(folder)
    desc = json.loads((folder / "policy.json").read_text())
    shutil.copyfile(folder / desc["weights"], REPO_ROOT / "policies" / f"{name}.pt")
    desc["weights"] = f"{name}.pt"
    target = REPO_ROOT / "policies" / f"{name}.json"
    write_text_atomic(target, json.dumps(desc, indent=2))
    for src, dst in (("episodes.csv", "episodes.csv"), ("curves.png", "curves.png")):
        if (folder / "curves.png").is_file():  # written when it was trained
            shutil.copyfile(folder / src, REPO_ROOT / "docs" / "bench" / f"learned_{name}_{dst}")
    return target


class BadInput(Exception):
    """Input problem reported with exit code 2 and no traceback."""


def parse_args(argv):
    p = argparse.ArgumentParser(prog="vsrl train --recipe", description=__doc__.split("\n\n")[0])
    p.add_argument("--recipe", choices=sorted(RECIPES), help="the recipe (needed unless --resume)")
    p.add_argument("--steps", type=int, help="training steps in total (default: the recipe's, or the "
                   "resumed run's own)")
    p.add_argument("--seed", type=int, help="seed (default 0; a resumed run keeps its own)")
    p.add_argument("--envs", type=int, help="parallel environments (default: the recipe's)")
    p.add_argument("--episode-steps", type=int, help="step budget of an episode (default: the recipe's)")
    p.add_argument("--minutes", type=float, help="wall-clock budget: stop training when it is spent")
    p.add_argument("--out", type=Path)
    p.add_argument("--resume", type=Path, metavar="RUN_DIR",
                   help="continue a stopped (or finished) recipe run from its folder's logs/ checkpoint")
    p.add_argument("--zero", action="store_true",
                   help="no training: a policy whose action is 0 (the base controller alone)")
    p.add_argument("--ship", metavar="NAME", help="also copy the policy to policies/NAME.json and its "
                   "curves to docs/bench/learned_NAME_*")
    p.add_argument("--replot", metavar="NAME", help="no training: redraw docs/bench/learned_NAME_curves.png "
                   "from docs/bench/learned_NAME_episodes.csv and policies/NAME.json")
    p.add_argument("--quiet", action="store_true")
    return p.parse_args(argv)


def _resumed_run(args) -> dict:
    """What ``--resume RUN_DIR`` continues: the run's policy.json training facts and episodes;
    fills in ``args`` (recipe, seed, envs, episode steps, steps) from them."""
    from . import training_stop
    from .training import read_episodes

    run = args.resume
    try:
        desc = json.loads((run / "policy.json").read_text())
        t = desc["training"]
        name, n_envs, max_steps = t["recipe"], int(t["n_envs"]), int(desc["env"]["max_steps"])
        training_stop.read_checkpoint_facts(run / "logs")
        episodes = read_episodes(run / "episodes.csv")
    except training_stop.CheckpointError as err:
        raise BadInput(f"--resume {run}: {err}") from None
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise BadInput(f"--resume {run}: not a recipe run folder (policy.json with the recipe's "
                       f"training facts, episodes.csv, logs/): {err!r}") from None
    if name not in RECIPES:
        raise BadInput(f"--resume {run}: unknown recipe {name!r} in {run / 'policy.json'}")
    if args.recipe is not None and args.recipe != name:
        raise BadInput(f"--resume {run}: a run of recipe {name!r}, not {args.recipe!r}")
    given = [o for o, v in (("--zero", args.zero), ("--seed", args.seed is not None),
                            ("--envs", args.envs is not None),
                            ("--episode-steps", args.episode_steps is not None)) if v]
    if given:
        raise BadInput(f"--resume {run}: {', '.join(given)} are the run's own ({run / 'policy.json'}); "
                       f"give only --steps, --minutes, --out, --ship, --quiet")
    args.recipe, args.seed, args.envs, args.episode_steps = name, int(t["seed"]), n_envs, max_steps
    if args.steps is None:
        args.steps = int(t.get("requested_steps", t["steps"]))
    return {"training": t, "episodes": episodes}


def main(argv, prog: str = "python -m vsrl.rl.recipes") -> int:
    """``vsrl train --recipe NAME ...`` (dispatched by ``vsrl.rl.training``); exit code."""
    args = parse_args(argv)
    try:
        return _main(args, list(argv), prog)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # a second stop signal (or one before the handler was installed)
        print("interrupted: aborted without writing", file=sys.stderr)
        return EXIT_INTERRUPTED


def _main(args, argv: list[str], prog: str) -> int:
    from vsrl.util.provenance import git_commit, machine

    from . import training_stop

    if args.replot:
        print(f"curves: {replot(args.replot)}")
        return EXIT_OK
    resumed = _resumed_run(args) if args.resume is not None else None
    if args.recipe is None:
        raise BadInput("--recipe NAME is needed (or --resume RUN_DIR)")
    if args.steps is not None and args.steps < 1:
        raise BadInput(f"--steps = {args.steps}: must be >= 1")
    seed = 0 if args.seed is None else args.seed
    out = args.out or args.resume or (REPO_ROOT / "logs" / "train" / "recipes" /
                                      f"{args.recipe}-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}")
    this_command = prog + " " + " ".join(shlex.quote(a) for a in argv)
    previous = resumed["training"] if resumed else None
    # a resumed run keeps the command that trains it from scratch; each segment keeps its own
    command = previous["command"] if previous else this_command
    commit = previous.get("commit") if previous else git_commit()
    at_start = previous.get("machine_at_start") if previous else machine()
    requested = RECIPES[args.recipe].steps if args.steps is None else args.steps
    with training_stop.GracefulStop(f"training of recipe {args.recipe}") as stop:
        if args.zero:
            model, episodes, wall, steps, out_of_time = zero_model(args.recipe, seed), [], 0.0, 0, False
        else:
            try:
                model, episodes, wall, steps, out_of_time = train(
                    args.recipe, steps=args.steps, seed=seed, n_envs=args.envs, quiet=args.quiet,
                    minutes=args.minutes, episode_steps=args.episode_steps, stop=stop,
                    resume=args.resume / "logs" if resumed else None,
                    episodes=resumed["episodes"] if resumed else None,
                    announce=f"training recipe {args.recipe} from step {{step}} to step {requested} "
                             f"(Ctrl-C: stop and save; twice: abort)")
            except training_stop.CheckpointError as err:
                raise BadInput(f"--resume {args.resume}: {err}") from None
        stop.check_abort()
        # where an uninterrupted run ends: the requested steps rounded up to whole rollouts
        rollout = rollout_steps(RECIPES[args.recipe], args.envs)
        end = -(-requested // rollout) * rollout
        interrupted = not args.zero and stop.requested and steps < end
        status = "interrupted" if interrupted else "time_limit" if out_of_time and steps < end else "done"
        path = save(out, args.recipe, model, episodes, wall, steps, seed, command, commit, at_start,
                    args.episode_steps, status=status, requested_steps=requested, n_envs=args.envs,
                    previous=previous, segment_command=this_command, checkpoint=not args.zero)
        if args.ship and not interrupted:
            path = ship(out, args.ship)
    if interrupted:
        print(f"{args.recipe}: interrupted at step {steps} of {requested}, {wall:.1f} s, {len(episodes)} "
              f"episodes; policy {path}" + (f" (not shipped to {args.ship})" if args.ship else "")
              + f"\ncontinue: vsrl train --recipe {args.recipe} --resume {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not args.quiet:
        print(f"{args.recipe}: {status}, {steps} steps in {wall:.0f} s, {len(episodes)} episodes; policy {path}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
