"""Command line: `python -m vsrl.sweep SWEEP.toml [--backend local|ray] [--workers N]
[--out DIR] [--only AXIS=LABEL[,LABEL]] [--set KEY=VALUE] [--limit N] [--retry-errors]
[--ray-address ADDR] [--summarize-only] [--replot]`.

Runs every point of a sweep (one episode each, rerun off, no figures), appends a JSON line per
finished point to OUT/results.jsonl and rebuilds OUT/results.csv and OUT/summary.md from it.
Restarting the same command resumes: points whose id is already in results.jsonl are skipped.
Ctrl-C or SIGTERM ends the running episodes at their next iteration and keeps the finished
ones (a second signal aborts at once). The loop is `vsrl.experiments.runner`, which Table 3
(`vsrl.report`) and the controller bench share.
The sweep file format is described in `vsrl.experiments.spec`. Exit codes: 0 done (even if some
points failed: they are recorded as status "error"), 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# vsrl.sim sets the renderer's environment (MUJOCO_GL, LP_NUM_THREADS) in one place; the
# workers inherit it, and the summary's machine line states what the episodes ran with.
import vsrl.sim  # noqa: E402, F401
from vsrl.experiments import results as res  # noqa: E402 - after vsrl.sim
from vsrl.experiments import spec  # noqa: E402
from vsrl.experiments.runner import make_jobs  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="sweep file (TOML), e.g. tasks/sweeps/robustness.toml")
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 2)),
                   help="parallel episodes (local processes, or CPUs of a local Ray instance)")
    p.add_argument("--out", type=Path, help="output folder (default: sweep.out or logs/sweeps/<name>)")
    p.add_argument("--only", action="append", default=[], metavar="AXIS=LABELS",
                   help="run only points whose AXIS label is one of LABELS (comma-separated)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="extra override for every point (changes the point ids)")
    p.add_argument("--limit", type=int, help="run at most N of the pending points")
    p.add_argument("--retry-errors", action="store_true", help="run points recorded as errors again")
    p.add_argument("--ray-address", help="existing Ray cluster (e.g. auto, ray://host:10001)")
    p.add_argument("--ray-working-dir", help="code folder to ship to a remote Ray cluster")
    p.add_argument("--note", default="", help="line added to summary.md (e.g. 'reduced run')")
    p.add_argument("--summarize-only", action="store_true", help="only rebuild results.csv / summary.md")
    p.add_argument("--replot", action="store_true",
                   help="run nothing, write no table: only redraw OUT/summary.png from results.jsonl")
    p.add_argument("--quiet", action="store_true")
    return p.parse_args(argv)


def out_dir(sweep: spec.Sweep, args) -> Path:
    if args.out is not None:
        return args.out
    if sweep.out is not None:
        return sweep.out if sweep.out.is_absolute() else REPO_ROOT / sweep.out
    return REPO_ROOT / "logs" / "sweeps" / sweep.name


def rebuild_tables(out: Path, sweep: spec.Sweep, note: str = "", selection: str = "",
                   current_ids: set[str] | None = None) -> list[dict]:
    """Rebuild results.csv and summary.md from the records in results.jsonl; with
    `current_ids`, only from those (records of points whose task file has changed since
    stay in results.jsonl but are left out, and the note says how many)."""
    from vsrl.util.atomic_files import write_text_atomic
    from vsrl.util.provenance import machine

    records = res.read_records(out)
    if current_ids is not None:
        stale = [r for r in records if r["id"] not in current_ids]
        records = [r for r in records if r["id"] in current_ids]
        if stale:
            note = (note + " " if note else "") + (
                f"{len(stale)} older records (task files edited since) are left out.")
    total = len(sweep.points)
    res.write_csv(records, out / "results.csv", sweep.axes)
    order = sweep.level_order()
    figure = draw_summary(out, sweep, records)
    text = res.summary_markdown(records, name=sweep.name, axes=sweep.axes, total=total,
                                machine=machine(), note=note, selection=selection, level_order=order,
                                split=sweep.split)
    if figure is not None:
        text = text.replace("\n### Per controller\n", "\n![summary](summary.png)\n\n### Per controller\n", 1)
    write_text_atomic(out / "summary.md", text)
    return records


def draw_summary(out: Path, sweep: spec.Sweep, records: list[dict]) -> Path | None:
    """OUT/summary.png from `records` (None when there is nothing to draw)."""
    from vsrl.experiments.figure import summary_figure

    return summary_figure(records, sweep.axes, out / "summary.png", level_order=sweep.level_order(),
                          title=f"sweep {sweep.name}: {len(records)} of {len(sweep.points)} episodes, "
                                "seeds pooled", split=sweep.split)


def check_overrides(sweep: spec.Sweep, jobs: list[dict], extra: list[str]) -> None:
    """Mistakes every point would share, found before any point runs (ConfigError, exit 2)
    instead of as one error record per point: a key of a sweep axis that no task file has,
    and a bad --set (each task file validated with the --set overrides alone)."""
    from vsrl.servo.config import check_keys, load_text, parse_override

    axis_keys = {".".join(parse_override(o)[0]) for pt in sweep.points for o in pt.overrides}
    check_keys(sorted(axis_keys), str(sweep.source))
    if extra:
        for task, text in {j["task"]: j["task_text"] for j in jobs}.items():
            load_text(text, task, list(extra))


def _selection(args) -> str:
    parts = [f"--only {o}" for o in args.only] + [f"--set {o}" for o in args.overrides]
    return " ".join(parts)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        sweep = spec.load(args.sweep)
        all_jobs = make_jobs(sweep, sweep.points, args.overrides)
        selected = {id(p) for p in spec.select(sweep.points, args.only)}
        jobs = [j for p, j in zip(sweep.points, all_jobs) if id(p) in selected]
        current_ids = {j["id"] for j in all_jobs}
    except (spec.SweepError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from vsrl.servo.config import ConfigError

    try:
        check_overrides(sweep, all_jobs, args.overrides)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.backend == "ray" and not args.summarize_only:
        try:
            import ray  # noqa: F401
        except ImportError:
            print("error: the ray backend needs `pip install 'vsrl[ray]'`", file=sys.stderr)
            return 2
    out = out_dir(sweep, args)
    out.mkdir(parents=True, exist_ok=True)
    if args.replot:
        figure = draw_summary(out, sweep, [r for r in res.read_records(out) if r["id"] in current_ids])
        print(f"figure: {figure}" if figure else f"error: {out} holds no records of this sweep to draw",
              file=sys.stdout if figure else sys.stderr)
        return 0 if figure else 2
    if args.summarize_only:
        rebuild_tables(out, sweep, args.note, _selection(args), current_ids)
        print(f"summary: {out / 'summary.md'}")
        return 0

    from vsrl.experiments import runner

    todo = runner.pending(jobs, out, args.retry_errors)
    if args.limit is not None:
        todo = todo[:args.limit]
    if not args.quiet:
        print(f"sweep {sweep.name}: {len(jobs)} points, {len(jobs) - len(todo)} already done or "
              f"skipped, {len(todo)} to run on {args.backend} x {args.workers}; out {out}")
    code = 0
    try:
        if runner.run_jobs(todo, out, backend=args.backend, workers=args.workers,
                           ray_address=args.ray_address, ray_working_dir=args.ray_working_dir,
                           progress=not args.quiet, desc=sweep.name):
            code = 130
    except KeyboardInterrupt:  # a second signal: no waiting for the running episodes
        code = 130
    finally:
        rebuild_tables(out, sweep, args.note, _selection(args), current_ids)
    if code:
        print("\ninterrupted: finished points are saved; run the same command to resume",
              file=sys.stderr)
    if not args.quiet:
        print(f"results: {out / 'results.csv'}\nsummary: {out / 'summary.md'}")
    return code


if __name__ == "__main__":
    sys.exit(main())
