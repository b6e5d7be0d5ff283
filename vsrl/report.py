"""Studies of the paper's results, run through the experiment engine (`vsrl.experiments`).

Table 3 over seeds (the default):
`python -m vsrl.report [--seeds N] [--first-seed S] [--workers W] [--out DIR]
[--max-iterations N] [--set KEY=VALUE] [--summarize-only] [--replot [PNG]] [--retry-errors]
[--backend local|ray] [--ray-address ADDR] [--quiet]`

Runs the Section 6.3 pair (tasks/6_3_hybrid.toml and tasks/6_3_ibvs.toml) on seeds S..S+N-1,
one episode per (controller, seed), on a local process pool or Ray, appending each finished
episode to OUT/results.jsonl (the resume state), then writes OUT/report.md, OUT/results.json
and OUT/table3.png from those records (`--replot [PNG]` runs nothing and only redraws the
figure, to PNG or OUT/table3.png, from OUT/results.json). Restarting the same command resumes:
an episode whose id (task text and overrides) is already recorded is not run again. Ctrl-C or
SIGTERM stops the running episodes, keeps the finished ones and still writes the (partial)
report. Exit codes: 0 done (episodes that raised are recorded as status "error"), 2 bad
arguments, 130 interrupted. The study itself is `vsrl.experiments.table3_report`.

The controller bench: `python -m vsrl.report controllers [options]`, the same as
`python -m vsrl.bench controllers` (`vsrl.experiments.controller_bench`).
"""

from __future__ import annotations

# vsrl.sim chooses the renderer (MUJOCO_GL) in one place; imported first so the header states
# what the episodes ran with (the spawned workers inherit this environment).
import vsrl.sim  # noqa: F401, I001

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from vsrl.experiments.table3_report import ReportError, run_table3  # noqa: E402
from vsrl.servo.config import ConfigError  # noqa: E402
from vsrl.util.provenance import REPO_ROOT  # noqa: E402

__all__ = ["main", "run_table3", "ReportError"]

EXIT_OK, EXIT_USAGE, EXIT_INTERRUPTED = 0, 2, 130


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.report", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=20, help="number of seeds (default 20)")
    p.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--workers", type=int, default=2, help="parallel episodes (default 2)")
    p.add_argument("--out", type=Path, default=REPO_ROOT / "logs" / "report",
                   help="output folder (default logs/report)")
    p.add_argument("--max-iterations", type=int, default=None,
                   help="iteration limit for both tasks (default: the tasks' own)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="extra config override for both tasks (repeatable)")
    p.add_argument("--summarize-only", action="store_true",
                   help="run nothing; rebuild the report from OUT/results.jsonl")
    p.add_argument("--replot", nargs="?", const="", default=None, type=str, metavar="PNG",
                   help="run nothing: redraw the figure (PNG, default OUT/table3.png) from OUT/results.json")
    p.add_argument("--retry-errors", action="store_true", help="run episodes stored as errors again")
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="local process pool (default) or Ray")
    p.add_argument("--ray-address", help="existing Ray cluster (e.g. auto, ray://host:10001)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no report on stdout")
    return p.parse_args(argv)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["controllers"]:
        from vsrl.experiments.controller_bench import main as controllers_main

        return controllers_main(argv[1:])
    if argv and not argv[0].startswith("-"):  # report takes one subcommand, controllers
        import difflib

        hint = "; did you mean 'controllers'?" if difflib.get_close_matches(argv[0], ["controllers"]) else ""
        print(f"error: unknown report {argv[0]!r}{hint} (`vsrl report` is Table 3; "
              "`vsrl report controllers` the controller ranking)", file=sys.stderr)
        return 2
    args = parse_args(argv)
    if args.replot is not None:
        from vsrl.experiments.table3_report import replot

        try:
            print(f"figure: {replot(args.out, Path(args.replot) if args.replot else None)}")
        except ReportError as err:
            print(f"error: {err}", file=sys.stderr)
            return EXIT_USAGE
        return EXIT_OK
    if args.seeds < 1:
        print(f"error: --seeds must be >= 1, got {args.seeds}", file=sys.stderr)
        return EXIT_USAGE
    if args.backend == "ray" and not args.summarize_only:
        try:
            import ray  # noqa: F401
        except ImportError:
            print("error: the ray backend needs `pip install 'vsrl[ray]'`", file=sys.stderr)
            return EXIT_USAGE
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    try:
        summary = run_table3(seeds, workers=args.workers, out=args.out,
                             max_iterations=args.max_iterations, overrides=args.overrides,
                             summarize_only=args.summarize_only, retry_errors=args.retry_errors,
                             progress=not args.quiet, backend=args.backend,
                             ray_address=args.ray_address)
    except (ReportError, ConfigError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    if not args.quiet:
        print((args.out / "report.md").read_text())
    print(f"report: {args.out / 'report.md'}", file=sys.stderr)
    return EXIT_INTERRUPTED if summary["episodes"]["interrupted"] else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
