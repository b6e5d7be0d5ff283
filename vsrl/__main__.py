"""The `vsrl` command (also `python -m vsrl`): one entry point with a subcommand per tool.

    vsrl run TASK.toml [options]        = python -m vsrl.run TASK.toml [options]
    vsrl sweep SWEEP.toml [options]     = python -m vsrl.sweep ...
    vsrl report [options]               = python -m vsrl.report ...
    vsrl train ALGO TASK.toml [options] = python -m vsrl.train ...
    vsrl bench WHICH [options]          = python -m vsrl.bench ...

Everything after the subcommand goes unchanged to that module's ``main(argv)``, and its exit
code is the command's (`vsrl run TASK --help` shows the run's options).
"""

from __future__ import annotations

import difflib
import importlib
import sys
import textwrap

from vsrl.bench import BENCHMARKS  # the table only: vsrl/bench/__init__.py imports nothing

#: subcommand -> (module with main(argv), one-line summary for `vsrl --help`).
COMMANDS = {
    "run": ("vsrl.run", "run one task (TOML) and write its trajectory, summary and figures"),
    "sweep": ("vsrl.sweep", "run every point of a sweep file (local pool or Ray), resumable"),
    "report": ("vsrl.report", "Table 3 over seeds beside the paper; `report controllers`: the ranking"),
    "train": ("vsrl.train", "train a deep-RL baseline or a learned controller's recipe (Stable-Baselines3)"),
    "bench": ("vsrl.bench", "benchmarks: " + ", ".join(BENCHMARKS)),
    "ros": ("vsrl.ros.__main__", "ROS 2: `ros sim` the task's scene as a robot (loopback-only DDS unless --network)"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: vsrl COMMAND [ARGS ...]", "",
             "Simulator and controllers for learning visual servo control (hybrid NN-RL / IBVS).", "",
             "commands:"]
    for name, (_, summary) in COMMANDS.items():
        wrapped = textwrap.wrap(summary, 96 - width, break_on_hyphens=False)
        lines += [f"  {name:<{width}}  {wrapped[0]}", *(f"  {'':<{width}}  {w}" for w in wrapped[1:])]
    lines += ["", "`vsrl COMMAND --help` shows the options of a command."]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] in (["-h"], ["--help"], ["help"]):
        print(usage())
        return 0
    if argv[:1] == ["--version"]:
        import vsrl

        print(f"vsrl {vsrl.__version__}")
        return 0
    if not argv or argv[0] not in COMMANDS:
        close = difflib.get_close_matches(argv[0], list(COMMANDS), n=1, cutoff=0.6) if argv else []
        problem = ("no command given" if not argv else f"unknown command {argv[0]!r}"
                   + (f"; did you mean {close[0]!r}?" if close else ""))
        print(f"{usage()}\n\nerror: {problem}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[argv[0]][0])
    if argv[0] == "bench":  # vsrl.bench's main lives in its __main__ module
        module = importlib.import_module("vsrl.bench.__main__")
    return module.main(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
