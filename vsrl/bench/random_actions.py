"""Random exploration on the arm, with the halting twist mapping and with the safe envelope.

`python -m vsrl.bench random-actions` (issue 24 point 2): the UR5 under ``action="twist"``,
uniform random actions in [-1, 1]^6 (scaled by IBVS's bounds, 0.25 m/s and 30 deg/s, and
saturated as IBVS's twist), one episode per seed 0..N-1 (``reset(seed=s)``; the actions from
``default_rng(s)``), exact features, ``--max-steps`` steps at most. Each task runs twice, with
``scene.twist_envelope`` "halt" (the arm stops, and the episode ends, at the hard singularity
threshold or a joint commanded into its limit margin) and "scale" (slowed toward a singularity
or a limit, never halted; ``vsrl.sim.twist_mapping``). It reports how the episodes end (status
counts: the servo's, or "truncated"), their lengths, and the share of the envelope's steps
whose joint motion the mapping slowed (``JointCommand.scale < 1`` with status OK at the step's
last re-mapping).

It also reports what the physics did: the largest joint speed |qdot| [rad/s] (the command is at
most pi) and the closest any joint came to its position limit [deg] (negative: past it).

Default configurations: tasks/6_1_1_ideal_qlearning.toml (the paper's Table 1 start, the one the
issue's 48-episode run used) and tasks/table1_near.toml (starts drawn around it), each on the
task's physics (50 ms MuJoCo steps), and tasks/table1_near.toml on the physics of the
ready-made arm ids (``vsrl.rl.ARM_PHYSICS``: 5 ms steps). ``--task`` (repeatable) and ``--set``
(applied to every task) choose others; ``--out FILE`` writes the markdown report (date,
machine, commit, command).
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .common import REPO_ROOT, machine

MODES = ("halt", "scale")


def default_configurations() -> list[tuple[str, tuple[str, ...]]]:
    """(task, overrides) of the default run (module docstring)."""
    from vsrl.rl import ARM_PHYSICS

    return [("tasks/6_1_1_ideal_qlearning.toml", ()), ("tasks/table1_near.toml", ()),
            ("tasks/table1_near.toml", tuple(ARM_PHYSICS))]


@dataclass
class ModeResult:
    task: str
    overrides: tuple[str, ...]
    envelope: str
    statuses: list[str] = field(default_factory=list)  # how each episode ended
    lengths: list[int] = field(default_factory=list)  # steps taken
    slowed: int = 0  # steps whose first mapping scaled the joint motion below 1
    steps: int = 0
    seconds: float = 0.0
    max_joint_speed: float = 0.0  # [rad/s] over every step's end state
    min_limit_distance: float = float("inf")  # [rad] to the nearest position limit

    def counts(self) -> dict[str, int]:
        return dict(collections.Counter(self.statuses).most_common())

    def row(self) -> str:
        n = np.array(self.lengths)
        counts = ", ".join(f"{k} {v}" for k, v in self.counts().items())
        faults = sum(s.endswith("_halt") for s in self.statuses)
        slowed = f"{100.0 * self.slowed / max(self.steps, 1):.0f} %"
        physics = (", ".join(o.removeprefix("scene.") for o in self.overrides
                             if "substeps" in o) or "task's")
        return (f"| `{Path(self.task).stem}` | {physics} | {self.envelope} | {counts} | "
                f"{faults}/{len(n)} | {int(np.median(n))} [{n.min()}, {n.max()}] | {n.mean():.1f} | "
                f"{slowed} | {self.max_joint_speed:.1f} | {np.degrees(self.min_limit_distance):.1f} |")


def run_mode(task: str, overrides, envelope: str, seeds: int, max_steps: int) -> ModeResult:
    """The random-action episodes of one task and envelope (module docstring)."""
    import gymnasium as gym

    import vsrl.rl  # noqa: F401 - registers the ids

    env = gym.make(vsrl.rl.ENV_ID, task=task, observation="normalised", action="twist",
                   reward="dense", max_steps=max_steps,
                   overrides=['features.source="exact"', 'scene.plant="arm"', 'scene.robot="ur5"',
                              *overrides, f'scene.twist_envelope="{envelope}"'])
    out = ModeResult(task, tuple(overrides), envelope)
    servo = env.unwrapped.servo
    plant, data = servo.task.plant, servo.physics.data
    lower, upper = plant.kinematics.lower, plant.kinematics.upper
    start = time.perf_counter()
    try:
        for seed in range(seeds):
            env.reset(seed=seed)
            rng = np.random.default_rng(seed)
            k = 0
            while True:
                _, _, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, 6).astype(np.float32))
                k += 1
                out.steps += 1
                cmd = plant.last_command
                out.slowed += cmd.status == 0 and cmd.scale < 1.0  # Status.OK, slowed not halted
                q = data.qpos
                out.max_joint_speed = max(out.max_joint_speed, float(np.max(np.abs(data.qvel))))
                out.min_limit_distance = min(out.min_limit_distance,
                                             float(np.min(np.minimum(q - lower, upper - q))))
                if terminated or truncated:
                    out.statuses.append(info["status"] if terminated else "truncated")
                    out.lengths.append(k)
                    break
    finally:
        env.close()
    out.seconds = time.perf_counter() - start
    return out


def report(results: list[ModeResult], seeds: int, max_steps: int, command: str) -> str:
    from vsrl.util.provenance import git_commit

    lines = [
        f"# Random actions on the UR5: halting mapping vs safe envelope "
        f"({time.strftime('%Y-%m-%d', time.gmtime())})",
        "",
        f"`{command}` - {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, commit "
        f"{git_commit()}, {machine()}",
        "",
        f"{seeds} episodes per row (seeds 0..{seeds - 1}: `reset(seed=s)`, actions from "
        f"`default_rng(s)`), uniform actions in [-1, 1]^6 under `action=\"twist\"` (x 0.25 m/s, "
        f"30 deg/s, then IBVS's saturation), exact features, at most {max_steps} steps. "
        "`scene.twist_envelope`: \"halt\" is today's mapping (the default of every task), "
        "\"scale\" the safe envelope (docs/environments.md). Ends: the servo's status "
        "(`target_lost`: no point in view for 50 iterations), or `truncated` at the budget. "
        "Slowed: share of steps whose joint motion the mapping scaled below 1 without halting "
        "(singularity, speed or joint-limit factor) at the step's last re-mapping.",
        "",
        "Max |qdot|: the largest joint speed at the end of a step [rad/s] (commands are at most "
        "pi); limit: the closest a joint came to its position limit [deg], negative past it.",
        "",
        "| task | physics | envelope | episode ends | halts | length: median [min, max] | "
        "mean length | slowed | max qdot | limit |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *[r.row() for r in results],
        "",
        "Wall time per row: " + ", ".join(f"{r.seconds:.1f} s" for r in results) + ".",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsrl.bench random-actions", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", dest="tasks", action="append", metavar="TOML",
                   help="task file (repeatable; default: the configurations of the module docstring)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting for every task given by --task")
    p.add_argument("--seeds", type=int, default=48, help="episodes per task and mode (seeds 0..N-1)")
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--out", type=Path, help="write the markdown report here")
    args = p.parse_args(sys.argv[1:] if argv is None else list(argv))
    if args.seeds < 1 or args.max_steps < 1:
        p.error("need --seeds >= 1 and --max-steps >= 1")
    from .common import prepare_process

    prepare_process()
    results = []
    configurations = ([(t, tuple(args.overrides)) for t in args.tasks] if args.tasks
                      else default_configurations())
    for task, overrides in configurations:
        path = Path(task)
        if not path.is_file() and not (REPO_ROOT / path).is_file():
            p.error(f"task file not found: {task}")
        for mode in MODES:
            r = run_mode(task, overrides, mode, args.seeds, args.max_steps)
            print(r.row(), flush=True)
            results.append(r)
    command = "python -m vsrl.bench random-actions " + " ".join(sys.argv[1:] if argv is None else argv)
    text = report(results, args.seeds, args.max_steps, command.strip())
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
