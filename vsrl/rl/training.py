"""Deep-RL baselines on the servo (issue 13): `python -m vsrl.train ALGO TASK [--steps N]
[--seed S] [--out DIR] [--set KEY=VALUE ...] [--observation features|grid|normalised] [--reward eq18|dense]
[--goal converge|area1] [--episode-steps N] [--resume RUN_DIR] [--quiet]`.

Trains Stable-Baselines3 (CPU, torch) on ``vsrl/Servo-v0`` of the task: DQN on the paper's
four discrete actions, PPO or SAC on the bounded camera twist. Defaults per algorithm:

* ``dqn``: grid observation (the tracked feature's cell, as the paper's NN-RL sees it), Eq 18
  reward, goal "area1" (the paper's step 1);
* ``ppo`` / ``sac``: feature-error observation, dense reward, goal "converge".

Episodes last at most ``--episode-steps`` control iterations (default 200; the task's
controller.max_iterations is meant for a whole servo). Outputs, in ``--out`` or
``logs/train/<task>/<algo>-<timestamp>/``: ``policy.json`` + ``policy.pt`` (``vsrl.rl.policy_file``;
run it with ``--set controller.kind="policy" --set controller.policy="PATH/policy.json"``),
``episodes.csv`` (per training episode: end step, return, length, status, success),
``curves.png`` (episode return and length over training steps), ``summary.json`` (status
"done" or "interrupted", steps done, wall time, the command) and ``logs/``, the resume
checkpoint (``vsrl.rl.training_stop``: model and optimiser state dicts, counters, DQN's and
SAC's replay buffer; SB3's own zip is never written or read, it unpickles arbitrary objects).

Stopping: the first Ctrl-C (SIGINT) or SIGTERM ends the training at the next step and writes
all of the above with the policy so far (status "interrupted", exit 3); a second one aborts at
once, writing nothing (exit 3). ``--resume RUN_DIR`` continues that run in RUN_DIR (or
``--out``): the model, optimiser and replay buffer from its ``logs/``, the same environment
and hyperparameters (its policy.json's, so the task and --set/--observation/... arguments
are not given again), until ``--steps`` in total (default: the run's own ``--steps``); the step
counter, episodes.csv and the curves carry on from where they stopped.

Exit codes as ``vsrl.run``: 0 done, 3 interrupted, 2 bad input (message names the file, key and
value, e.g. a run folder without a checkpoint), 1 unexpected error.

`vsrl train --recipe NAME [...]` trains a learned controller of issue 24.4 instead (residual on
IBVS, IBVS gain, end-to-end; its options and outputs: ``vsrl.rl.recipes``).
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import json
import shlex
import sys
import time
import traceback
from pathlib import Path

EXIT_OK, EXIT_UNEXPECTED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 3
REPO_ROOT = Path(__file__).resolve().parents[2]
ALGORITHMS = ("dqn", "ppo", "sac")
DEFAULTS = {"dqn": dict(observation="grid", action="discrete", reward="eq18", goal="area1"),
            "ppo": dict(observation="features", action="twist", reward="dense", goal="converge"),
            "sac": dict(observation="features", action="twist", reward="dense", goal="converge")}
#: Hyperparameters (small MLPs, CPU). DQN: a short-horizon discount (Eq 18 pays every cell
#: crossed, so 0.9 looks ~10 decisions ahead), exploration over the first 30 % of the budget.
HYPERPARAMETERS = {
    "dqn": dict(learning_rate=1e-3, buffer_size=50_000, learning_starts=500, batch_size=64,
                gamma=0.9, train_freq=4, gradient_steps=1, target_update_interval=500,
                exploration_fraction=0.3, exploration_final_eps=0.05,
                policy_kwargs=dict(net_arch=[64, 64])),
    "ppo": dict(learning_rate=3e-4, n_steps=512, batch_size=64, gamma=0.99,
                policy_kwargs=dict(net_arch=[64, 64])),
    "sac": dict(learning_rate=3e-4, buffer_size=50_000, learning_starts=500, batch_size=64,
                gamma=0.99, policy_kwargs=dict(net_arch=[64, 64])),
}


class BadInput(Exception):
    """Input problem reported with exit code 2 and no traceback."""


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.train", description=__doc__.split("\n\n")[0])
    p.add_argument("algo", choices=ALGORITHMS, help="dqn (discrete paper actions), ppo or sac (twist)")
    p.add_argument("task", type=Path, nargs="?",
                   help="task config (TOML), e.g. tasks/6_1_1_ideal_qlearning.toml (not with --resume)")
    p.add_argument("--steps", type=int, help="training steps in total (control iterations; "
                   "default 20000, or the resumed run's own)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="output folder (default logs/train/<task>/<algo>-<timestamp>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set scene.plant=\"free\"")
    p.add_argument("--observation", choices=("features", "grid", "normalised"))
    p.add_argument("--reward", choices=("eq18", "dense"))
    p.add_argument("--goal", choices=("converge", "area1"))
    p.add_argument("--episode-steps", type=int, default=200, help="step budget of an episode")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR",
                   help="continue an interrupted (or finished) run from its folder's logs/ checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def env_keywords(args) -> dict:
    kw = dict(DEFAULTS[args.algo])
    for key in ("observation", "reward", "goal"):
        if getattr(args, key) is not None:
            kw[key] = getattr(args, key)
    return kw


class _Progress:
    """SB3 callback: a tqdm bar over the training steps and the record of finished episodes
    (SB3's own progress_bar needs rich, which vsrl does not depend on)."""

    def __new__(cls, total: int, quiet: bool, episodes: list[dict] | None = None):
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm import tqdm

        class Progress(BaseCallback):
            def __init__(self):
                super().__init__()
                self.episodes: list[dict] = list(episodes or [])  # a resumed run's, continued
                self.bar = None

            def _on_training_start(self):
                self.bar = tqdm(total=total, initial=self.num_timesteps, unit="step", disable=quiet,
                                dynamic_ncols=True)

            def _on_step(self) -> bool:
                for info in self.locals.get("infos", ()):
                    ep = info.get("episode")
                    if ep is not None:
                        self.episodes.append({"step": self.num_timesteps, "return": float(ep["r"]),
                                              "length": int(ep["l"]), "status": info.get("status", ""),
                                              "success": bool(info.get("is_success", False))})
                        recent = self.episodes[-20:]
                        self.bar.set_postfix(ret=f"{sum(e['return'] for e in recent) / len(recent):.1f}",
                                             success=f"{sum(e['success'] for e in recent)}/{len(recent)}", refresh=False)
                self.bar.update(self.num_timesteps - self.bar.n)
                return True

            def _on_training_end(self):
                self.bar.close()

        return Progress()


def make_model(algo: str, env, seed: int):
    import stable_baselines3 as sb3

    cls = {"dqn": sb3.DQN, "ppo": sb3.PPO, "sac": sb3.SAC}[algo]
    return cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **HYPERPARAMETERS[algo])


def train(algo: str, task: Path, *, steps: int, seed: int = 0, overrides=(), env_kwargs: dict,
          episode_steps: int = 200, quiet: bool = True, stop=None, resume: Path | None = None,
          episodes: list[dict] | None = None):
    """Train ``algo`` on the task's ``vsrl/Servo-v0``; (model, env, episodes, wall time [s]).

    ``steps``: the total step count to reach. ``stop``: a ``training_stop.GracefulStop`` whose
    request ends the training early. ``resume``: a checkpoint folder (``training_stop``) to
    continue from, the model re-seeded with ``resume_seed(seed, steps done)``; ``episodes``:
    the resumed run's episode records, continued. ConfigError / ValueError for a bad task,
    override or keyword; ``training_stop.CheckpointError`` for a bad checkpoint."""
    import gymnasium as gym
    import torch
    from stable_baselines3.common.monitor import Monitor

    import vsrl.rl  # noqa: F401 - registers vsrl/Servo-v0

    torch.set_num_threads(1)  # tiny MLPs: threads only contend (tests/conftest.py)
    env = Monitor(gym.make("vsrl/Servo-v0", task=str(task), overrides=list(overrides),
                           max_steps=episode_steps, **env_kwargs), info_keywords=())
    from vsrl.rl import training_stop

    done = 0
    if resume is not None:
        done = training_stop.read_checkpoint_facts(resume)["counters"]["num_timesteps"]
    model = make_model(algo, env, seed if resume is None else training_stop.resume_seed(seed, done))
    if resume is not None:
        training_stop.load_checkpoint(model, resume)
    progress = _Progress(steps, quiet, episodes)
    callbacks = [progress] + ([stop.callback()] if stop is not None else [])
    t0 = time.perf_counter()
    if steps > model.num_timesteps:
        # reset_num_timesteps=False: SB3 counts on from the restored num_timesteps to `steps`.
        model.learn(total_timesteps=steps - model.num_timesteps, callback=callbacks,
                    reset_num_timesteps=False)
    return model, env, progress.episodes, time.perf_counter() - t0


EPISODE_FIELDS = ["step", "return", "length", "status", "success"]


def write_episodes(path: Path, episodes: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=EPISODE_FIELDS)
        w.writeheader()
        w.writerows(episodes)


def read_episodes(path: Path) -> list[dict]:
    """The records of an ``episodes.csv`` (as :func:`write_episodes` wrote them)."""
    with path.open(newline="") as f:
        return [{"step": int(r["step"]), "return": float(r["return"]), "length": int(r["length"]),
                 "status": r["status"], "success": r["success"] == "True"} for r in csv.DictReader(f)]


def plot_curves(path: Path, episodes: list[dict], title: str) -> None:
    """Episode return and length over training steps (points, and a 20-episode mean)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    steps = np.array([e["step"] for e in episodes], dtype=float)
    for ax, key, label in ((axes[0], "return", "episode return\n(sum of rewards)"),
                           (axes[1], "length", "episode length\n[iterations]")):
        y = np.array([e[key] for e in episodes], dtype=float)
        ax.plot(steps, y, ".", alpha=0.4, label="episodes")
        if len(y) >= 2:
            w = min(20, len(y))
            ax.plot(steps[w - 1:], np.convolve(y, np.ones(w) / w, mode="valid"), "-", label=f"mean of {w}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[0].set_title(title)
    axes[1].set_xlabel("training step [control iterations]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def evaluate(model, env, episodes: int = 1) -> list[dict]:
    """Deterministic episodes of ``model`` on ``env``: return, length, status, success."""
    out = []
    for k in range(episodes):
        obs, _ = env.reset(seed=k)
        total, n, done = 0.0, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, info = env.step(action)
            total, n, done = total + r, n + 1, term or trunc
        out.append({"return": total, "length": n, "status": info["status"],
                    "success": bool(info["is_success"])})
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a == "--recipe" or a.startswith("--recipe=") for a in argv):
        # The learned controllers' recipes (issue 24.4): their own options (vsrl.rl.recipes).
        from vsrl.rl import recipes

        return recipes.main(argv, prog="vsrl train")
    args = parse_args(argv)
    args.argv = argv
    try:
        return _main(args)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # a second stop signal (or one before the handler was installed)
        print("interrupted: aborted without writing", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception:  # noqa: BLE001 - last resort: report, exit 1
        traceback.print_exc()
        return EXIT_UNEXPECTED


def _resumed_run(args) -> dict:
    """What ``--resume RUN_DIR`` continues: the run's policy.json facts and its episodes."""
    from vsrl.rl import training_stop

    run = args.resume
    desc_path = run / "policy.json"
    try:
        desc = json.loads(desc_path.read_text())
        training_stop.read_checkpoint_facts(run / "logs")
        episodes = read_episodes(run / "episodes.csv")
    except training_stop.CheckpointError as err:
        raise BadInput(f"--resume {run}: {err}") from None
    except (OSError, ValueError, KeyError) as err:
        raise BadInput(f"--resume {run}: not a vsrl train run folder (policy.json, episodes.csv, "
                       f"logs/): {err}") from None
    if args.task is not None or args.overrides or args.observation or args.reward or args.goal:
        raise BadInput(f"--resume {run}: the task, --set, --observation, --reward and --goal are "
                       f"the run's own ({desc_path}); give only --steps, --out, --quiet")
    return {"desc": desc, "episodes": episodes}


def _main(args) -> int:
    from vsrl.rl import policy_file as policies
    from vsrl.rl import training_stop
    from vsrl.servo.config import ConfigError
    from vsrl.rl.gym_env import load_task, resolve_task

    resumed = _resumed_run(args) if args.resume is not None else None
    if resumed is not None:
        desc = resumed["desc"]
        if desc.get("algorithm") != args.algo:
            raise BadInput(f"--resume {args.resume}: a {desc.get('algorithm')} run, not {args.algo}")
        t = desc["training"]
        args.task, args.overrides = Path(desc["task"]["file"]), list(desc["task"]["overrides"])
        args.seed, args.episode_steps = t["seed"], desc["env"]["max_steps"]
        if args.steps is None:
            args.steps = t.get("requested_steps", t["steps"])
        kw = {k: desc["env"][k] for k in ("observation", "action", "reward", "goal")}
    elif args.task is None:
        raise BadInput("a task is needed (or --resume RUN_DIR)")
    if args.steps is None:
        args.steps = 20_000
    if args.steps < 1:
        raise BadInput(f"--steps = {args.steps}: must be >= 1")
    if args.episode_steps < 1:
        raise BadInput(f"--episode-steps = {args.episode_steps}: must be >= 1")
    task = resolve_task(args.task)
    try:
        cfg, _ = load_task(task, args.overrides)
    except ConfigError as err:
        raise BadInput(str(err)) from None
    if resumed is None:
        kw = env_keywords(args)
    out = args.out or args.resume or (REPO_ROOT / "logs" / "train" / cfg.task.name /
                                      f"{args.algo}-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S-%f')}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BadInput(f"output folder {out} is not writable: {err}") from None
    previous = resumed["desc"]["training"] if resumed else {}
    with training_stop.GracefulStop() as stop:
        print(f"training {args.algo} to step {args.steps} (Ctrl-C: stop and save; twice: abort)",
              file=sys.stderr, flush=True)
        try:
            model, env, episodes, wall = train(
                args.algo, task, steps=args.steps, seed=args.seed, overrides=args.overrides,
                env_kwargs=kw, episode_steps=args.episode_steps, quiet=args.quiet, stop=stop,
                resume=args.resume / "logs" if resumed else None,
                episodes=resumed["episodes"] if resumed else None)
        except (ConfigError, ValueError) as err:  # CheckpointError is a ValueError
            raise BadInput(str(err)) from None
        stop.check_abort()
        interrupted = stop.requested and model.num_timesteps < args.steps
        status = "interrupted" if interrupted else "done"
        try:
            final = evaluate(model, env)[0]
        finally:
            env.close()
        wall_total = previous.get("wall_time_s", 0.0) + wall
        segments = previous.get("segments", []) + [
            {"command": ["vsrl", "train", *args.argv], "steps": [int(previous.get("steps", 0)), int(model.num_timesteps)],
             "wall_time_s": round(wall, 3), "status": status}]
        training = {"steps": int(model.num_timesteps), "requested_steps": args.steps, "seed": args.seed,
                    "status": status, "wall_time_s": round(wall_total, 3), "episodes": len(episodes),
                    "hyperparameters": policies.jsonable(HYPERPARAMETERS[args.algo]),
                    "command": _command(args, kw), "segments": segments,
                    "deterministic_episode": final}
        facts = {"env": {**kw, "max_steps": args.episode_steps},
                 "task": {"name": cfg.task.name, "file": str(args.task), "overrides": list(args.overrides)},
                 "action_map": env.unwrapped.actions.describe(), "training": training}
        path = policies.save(out / "policy.json", model, args.algo, facts)
        write_episodes(out / "episodes.csv", episodes)
        plot_curves(out / "curves.png", episodes, f"{args.algo.upper()} on {cfg.task.name} "
                    f"({kw['observation']}, {kw['action']}, {kw['reward']}, goal {kw['goal']})"
                    + (" - interrupted" if interrupted else ""))
        training_stop.save_checkpoint(model, out / "logs", {"run": str(out)})
        summary = {"status": status, "algorithm": args.algo, "task": cfg.task.name,
                   **{k: training[k] for k in ("steps", "requested_steps", "seed", "wall_time_s",
                                               "episodes", "command", "segments")},
                   "exit_code": EXIT_INTERRUPTED if interrupted else EXIT_OK}
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if not args.quiet or interrupted:
        print(f"{args.algo}: {status} at step {model.num_timesteps} of {args.steps}, "
              f"{wall:.1f} s, {len(episodes)} episodes; "
              f"deterministic episode: {final['status']} after {final['length']} steps, "
              f"return {final['return']:.1f}\npolicy: {path}"
              + (f"\ncontinue: vsrl train {args.algo} --resume {out}" if interrupted else ""),
              file=sys.stderr if interrupted else sys.stdout)
    return EXIT_INTERRUPTED if interrupted else EXIT_OK


def _command(args, kw) -> str:
    """The command line that trains this run from scratch (every setting spelled out)."""
    sets = " ".join(f"--set {shlex.quote(o)}" for o in args.overrides)
    return (f"vsrl train {args.algo} {args.task} --steps {args.steps} --seed {args.seed} "
            f"--episode-steps {args.episode_steps} --observation {kw['observation']} "
            f"--reward {kw['reward']} --goal {kw['goal']} {sets}").strip()


if __name__ == "__main__":
    sys.exit(main())
