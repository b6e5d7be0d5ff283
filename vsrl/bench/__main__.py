"""`python -m vsrl.bench NAME [options]` (also `vsrl bench NAME`), one benchmark of the table
in vsrl/bench/__init__.py; `vsrl bench NAME --help` shows its options."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import BENCHMARKS
from .common import DEFAULT_TASK


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.bench", description=__doc__)
    sub = p.add_subparsers(dest="which", required=True, metavar="NAME")
    # Every benchmark, in the table's order, so --help lists them all; the ones with a main
    # of their own are dispatched before this parser runs (main below).
    for name, (_, summary) in BENCHMARKS.items():
        sub.add_parser(name, help=summary, description=summary)
    for name in ("loop", "learning"):
        s = sub.choices[name]
        s.add_argument("--task", type=Path, default=DEFAULT_TASK)
        s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
        s.add_argument("--torch-threads", type=int, default=1)
        s.add_argument("--json", type=Path, help="also write the report as JSON here")
    loop = sub.choices["loop"]
    loop.add_argument("--iterations", type=int, default=600, help="iterations per episode")
    loop.add_argument("--repeats", type=int, default=1, help="episodes; medians are taken over them")
    loop.add_argument("--rerun", choices=["save", "off"], default="save",
                      help="save: log to an .rrd file (temporary folder); off: no logging")
    loop.add_argument("--jpeg-quality", type=int, default=75, help="0 = raw images")
    loop.add_argument("--no-fill-db", action="store_true",
                      help="train on the episode's own database instead of a full one")
    loop.add_argument("--foreground", action="store_true",
                      help="train and write the log inside the loop instead of on worker threads")
    timebase = sub.choices["timebase"]
    timebase.add_argument("--iterations", type=int, default=200)
    timebase.add_argument("--json", type=Path, help="also write the report as JSON here")
    gym = sub.choices["gym"]
    gym.add_argument("--task", type=Path, help="default tasks/6_3_ibvs.toml")
    gym.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    gym.add_argument("--iterations", type=int, default=300)
    gym.add_argument("--repeats", type=int, default=3)
    gym.add_argument("--json", type=Path, help="also write the report as JSON here")
    micro = sub.choices["micro"]
    micro.add_argument("--frames", type=int, default=100, help="recorder frames")
    micro.add_argument("--json", type=Path, help="also write the report as JSON here")
    learning = sub.choices["learning"]
    learning.add_argument("--repeats", type=int, default=300)
    learning.add_argument("--iteration-ms", type=float,
                          help="full iteration to compare with (default: measure it)")
    return p.parse_args(argv)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and not argv[0].startswith("-") and argv[0] not in BENCHMARKS:
        import difflib

        close = difflib.get_close_matches(argv[0], list(BENCHMARKS), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        print(f"error: unknown benchmark {argv[0]!r}{hint} (benchmarks: {', '.join(BENCHMARKS)})",
              file=sys.stderr)
        return 2
    # Benchmarks with their own options: each module's main(argv) parses them.
    module = BENCHMARKS.get(argv[0], (None,))[0] if argv else None
    if module is not None:
        import importlib

        return importlib.import_module(module).main(argv[1:])
    args = parse_args(argv)
    if args.which == "timebase":
        from .timebase import format_reports, run_timebase_benchmark

        reports = run_timebase_benchmark(args.iterations)
        print(format_reports(reports))
        payload = [r.__dict__ for r in reports]
    elif args.which == "gym":
        from .env_step import DEFAULT_TASK as GYM_TASK, run_gym_benchmark

        r = run_gym_benchmark(args.task or GYM_TASK, args.overrides, args.iterations, args.repeats)
        print(r.format())
        payload = {**r.__dict__, "ratio": r.ratio}
    elif args.which == "micro":
        from .micro import run_micro_benchmark

        r = run_micro_benchmark(args.frames)
        print(r.format())
        payload = r.__dict__
    elif args.which == "loop":
        from .loop import run_loop_benchmark

        reports = [run_loop_benchmark(args.task, args.overrides, iterations=args.iterations,
                                      rerun=args.rerun, jpeg_quality=args.jpeg_quality or None,
                                      fill_db=not args.no_fill_db, torch_threads=args.torch_threads,
                                      background=not args.foreground)
                   for _ in range(args.repeats)]
        for r in reports:
            print(r.format(), end="\n\n")
        if len(reports) > 1:
            print(f"median ratio over {len(reports)} episodes: "
                  f"{np.median([r.ratio for r in reports]):.2f}")
        payload = [r.__dict__ for r in reports]
    else:
        from .learning import run_learning_benchmark

        r = run_learning_benchmark(args.task, args.overrides, repeats=args.repeats,
                                   iteration_ms=args.iteration_ms, torch_threads=args.torch_threads)
        print(r.format())
        payload = r.__dict__
    if args.json:
        args.json.write_text(json.dumps(payload, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
