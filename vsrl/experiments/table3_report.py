"""Table 3 of the paper over seeds (Section 6.3), as a study of the experiment engine.

The Section 6.3 pair (tasks/6_3_hybrid.toml and tasks/6_3_ibvs.toml) on seeds S..S+N-1 is a
sweep (`table3_sweep`): a `controller` axis whose two levels swap the task file, crossed with
`run.seed`, seeds slowest so that an interrupted report still has pairs. Its points run as
any sweep's do (`vsrl.experiments.runner`: local pool or Ray, one record per episode in
OUT/results.jsonl, resumable); each record also keeps the episode's error-norm curve [px],
one value per iteration (NaN as null). From the records of the current points this module
builds the summary (OUT/results.json) and renders OUT/report.md and OUT/table3.png, each
written atomically. The statistics are the pure functions of `vsrl.experiments.table3`.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vsrl.servo.config import load_text
from vsrl.telemetry import to_jsonable
from vsrl.util.atomic_files import atomic_write, write_json_atomic, write_text_atomic
from vsrl.util.provenance import REPO_ROOT, git_commit, machine_facts

from . import results as res
from . import runner, spec
from . import table3 as t3
from .results import as_float
from .worker import RUN_OVERRIDES

# Table 3 of the paper: error norm [px] at these iterations, and the final one.
PAPER_ITERATIONS = (1, 10, 50, 100, 150, 200, 350, 400, 500, 600)
PAPER_TABLE3 = {
    "hybrid": (403.7609, 273.9805, 213.1674, 215.5603, 207.8240, 202.9533, 110.3929, 94.1564,
               69.0146, 80.4814),
    "ibvs": (403.7609, 308.0754, 244.9577, 273.1588, 260.7672, 235.5450, 164.3518, 146.0785,
             116.3632, 93.6269),
}
PAPER_FINAL = {"hybrid": (28.2320, 843), "ibvs": (29.9702, 1189)}  # (error norm [px], iterations)
TASKS = {"hybrid": "tasks/6_3_hybrid.toml", "ibvs": "tasks/6_3_ibvs.toml"}
#: The trajectory arrays each Table 3 record keeps (error norm [px], shape (T,)).
CURVES = ("error_norm",)

#: Averaged crossing (see `vsrl.experiments.table3.first_crossing`): window [iterations] and level [px].
CROSS_WINDOW = 25
CROSS_LEVEL_PX = 60.0


class ReportError(ValueError):
    """Bad arguments to the report (no seeds, workers < 1, an unusable output folder)."""


HOLD_RULE = (
    "A run that stopped before an iteration counts with its last finite error norm there: a "
    "converged camera is at rest, and runs that ended otherwise (target lost, iteration limit) "
    "are held the same way. Error norms are NaN on iterations where not all four points were "
    "visible; statistics skip them. A cell notes n when it has fewer runs than the controller "
    "and how many runs in it are held.")
CROSS_RULE = (
    "Under sigma = 10 px noise the 30 px stop is partly a noise event, and both controllers "
    "share the noise stream of a seed, so they often stop on the same lucky draw. The crossing "
    f"is the first iteration at which the trailing {CROSS_WINDOW}-iteration moving average of "
    f"the error norm (over the finite values in the window) is below {CROSS_LEVEL_PX:.0f} px; "
    "a converged run is held at rest for the window after its stop. NaN if never.")


# --------------------------------------------------------------------------------------------
# The study as a sweep: points, jobs, records.


def table3_sweep(seeds: Sequence[int], overrides: Sequence[str] = (),
                 max_iterations: int | None = None) -> spec.Sweep:
    """The Section 6.3 pair on `seeds` as a sweep. A point's overrides: the user's first, then
    the iteration limit, then the seed (later overrides win, so --set cannot change the seed);
    every episode also runs with the workers' `RUN_OVERRIDES` (no recording or figures)."""
    common = [*overrides] + ([f"controller.max_iterations={int(max_iterations)}"]
                             if max_iterations is not None else [])
    points = [spec.Point(labels={"controller": name, "run.seed": spec.label_of(int(seed))},
                         task=task, overrides=(*common, f"run.seed={int(seed)}"))
              for seed in seeds for name, task in TASKS.items()]
    # A source in the repository root: the task paths resolve there, whatever the CWD.
    return spec.Sweep(name="table3", source=REPO_ROOT / "table3", task=TASKS["hybrid"],
                      mode="grid", points=points, axes=["controller", "run.seed"])


def make_jobs(seeds: Sequence[int], overrides: Sequence[str] = (),
              max_iterations: int | None = None) -> list[dict]:
    """One job per (seed, controller), as `runner.make_jobs`, keeping the error-norm curve.
    Every config is validated here, in the parent: a bad --set raises ConfigError before any
    worker starts."""
    sweep = table3_sweep(seeds, overrides, max_iterations)
    jobs = runner.make_jobs(sweep, sweep.points, curves=list(CURVES))
    for job in jobs:
        load_text(job["task_text"], job["task"], job["overrides"] + list(RUN_OVERRIDES))
    return jobs


def job_key(job_or_record: dict) -> tuple[str, int]:
    """(controller, seed) of a job or a record, from its labels."""
    labels = job_or_record["labels"]
    return labels["controller"], int(labels["run.seed"])


def stored_records(jobs: list[dict], out: Path) -> tuple[dict, int]:
    """Records of OUT/results.jsonl matching the jobs' ids, keyed (controller, seed), with the
    controller and seed of the key (the record's own `controller` is the registry's label);
    and how many of these (controller, seed) have only records of other settings (other ids:
    another task text, iteration limit or --set)."""
    ids = {j["id"]: job_key(j) for j in jobs}
    current, others = {}, set()
    for rec in res.read_records(out):
        if rec["id"] in ids:
            key = ids[rec["id"]]
            current[key] = {**rec, "controller": key[0], "seed": key[1]}
        elif isinstance(rec.get("labels"), dict) and {"controller", "run.seed"} <= set(rec["labels"]):
            others.add(job_key(rec))
    stale = len((others & set(ids.values())) - set(current))
    return current, stale


# --------------------------------------------------------------------------------------------
# Summary: records -> one dict (results.json), rendered to report.md and table3.png.


def header(seeds: Sequence[int], overrides: Sequence[str], max_iterations: int | None) -> dict:
    """When, where and from what code and settings the report was made."""
    return {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine_facts(),
        "git_commit": git_commit(),
        "seeds": [int(s) for s in seeds],
        "tasks": dict(TASKS),
        "overrides": list(overrides),
        "max_iterations_override": max_iterations,
    }


def _curve(rec: dict) -> np.ndarray:
    return t3.as_curve(rec.get("error_norm") or [])


def _crossing(rec: dict) -> float:
    """Averaged crossing of one run; a converged run is held at rest for one window past its
    stop (its average can still be falling when it stops under 30 px)."""
    c = _curve(rec)
    if rec.get("converged"):
        c = t3.hold_last(c, len(c) + CROSS_WINDOW - 1)
    return t3.first_crossing(c, CROSS_WINDOW, CROSS_LEVEL_PX)


def run_row(rec: dict) -> dict:
    """One run's line of the per-seed table (no curve)."""
    ok = rec.get("status") != "error"
    return {
        "controller": rec["controller"], "seed": rec["seed"], "status": rec.get("status"),
        "converged": bool(rec.get("converged")),
        "iterations": rec.get("iterations"),
        "camera_path_length_m": rec.get("camera_path_length_m"),
        "rl_active_fraction": rec.get("rl_active_fraction"),
        "final_error_norm_px": t3.last_finite(_curve(rec)) if ok else t3.NAN,
        "final_position_error_m": rec.get("final_position_error_m"),
        "final_orientation_error_deg": rec.get("final_orientation_error_deg"),
        # IBVS alone has no step 1 (summarize reports its first iteration there).
        "step1_end_iteration": rec.get("step1_end_iteration") if rec["controller"] == "hybrid" else None,
        "crossing_iteration": _crossing(rec) if ok else t3.NAN,
        "wall_time_s": rec.get("wall_time_s"),
        "error": rec.get("error", ""),
    }


def controller_stats(name: str, records: list[dict]) -> dict:
    """Table 3 cells, convergence, path length and crossing of one controller's runs (records
    that raised are left out and only counted)."""
    ok = [r for r in records if r.get("status") != "error"]
    curves = [_curve(r) for r in ok]
    at = np.array([t3.error_at_iterations(c, PAPER_ITERATIONS) for c in curves]).reshape(
        len(curves), len(PAPER_ITERATIONS))
    lengths = np.array([len(c) for c in curves])
    # `held`: runs that had ended before the iteration and count with their last value.
    cells = {str(k): t3.quartiles(at[:, j]) | {"held": int((lengths < k).sum())}
             for j, k in enumerate(PAPER_ITERATIONS)}
    cells["final"] = t3.quartiles([t3.last_finite(c) for c in curves]) | {"held": 0}
    conv = [r for r in ok if r.get("converged")]
    statuses: dict[str, int] = {}
    for r in records:
        statuses[r.get("status", "?")] = statuses.get(r.get("status", "?"), 0) + 1
    crossings = [_crossing(r) for r in ok]
    band = t3.error_band(curves)
    return {
        "runs": len(ok), "errors": len(records) - len(ok), "statuses": statuses,
        "table3": cells,
        "paper_table3": dict(zip(map(str, PAPER_ITERATIONS), PAPER_TABLE3[name])) | {
            "final": PAPER_FINAL[name][0]},
        "converged": len(conv),
        "iterations_to_converge": t3.quartiles([r["iterations"] for r in conv]),
        "paper_iterations": PAPER_FINAL[name][1],
        "camera_path_length_m": t3.quartiles([as_float(r.get("camera_path_length_m")) for r in ok]),
        "crossing_iteration": t3.quartiles(crossings),
        "crossed": int(np.isfinite(crossings).sum()) if crossings else 0,
        # Per-iteration band of the figure; index i is iteration i + 1.
        "band": {k: np.round(band[k], 3) for k in ("q25", "median", "q75")},
    }


def paired_stats(by_key: dict, seeds: Sequence[int]) -> dict:
    """hybrid - IBVS per seed (seeds where both have a non-error record): iterations over
    seeds where both converged, path length over all, crossing where both crossed."""
    pairs = [(by_key[("hybrid", s)], by_key[("ibvs", s)]) for s in seeds
             if ("hybrid", s) in by_key and ("ibvs", s) in by_key
             and "error" not in (by_key[("hybrid", s)].get("status"), by_key[("ibvs", s)].get("status"))]

    def column(f):
        return [f(h) for h, _ in pairs], [f(i) for _, i in pairs]

    def iters(r):
        return float(r["iterations"]) if r.get("converged") else t3.NAN

    return {
        "seeds": len(pairs),
        "iterations_to_converge": t3.paired_difference(*column(iters)),
        "camera_path_length_m": t3.paired_difference(
            *column(lambda r: as_float(r.get("camera_path_length_m")))),
        "crossing_iteration": t3.paired_difference(*column(_crossing)),
    }


def build_summary(records: dict, jobs: list[dict], head: dict, *, stale: int = 0,
                  interrupted: bool = False) -> dict:
    """The whole report as a JSON-ready dict (results.json); `records` is keyed (controller,
    seed) and holds only current records (matching digests)."""
    seeds = head["seeds"]
    expected = len(jobs)
    per = {name: [records[(name, s)] for s in seeds if (name, s) in records] for name in TASKS}
    summary = {
        "header": head,
        "episodes": {"expected": expected, "finished": len(records),
                     "errors": sum(r.get("status") == "error" for r in records.values()),
                     "partial": len(records) < expected, "interrupted": interrupted,
                     "out_of_date_files": stale,
                     "wall_time_s_sum": sum(float(r.get("wall_time_s") or 0) for r in records.values())},
        "rules": {"hold": HOLD_RULE, "crossing": CROSS_RULE,
                  "crossing_window": CROSS_WINDOW, "crossing_level_px": CROSS_LEVEL_PX},
        "iterations": list(PAPER_ITERATIONS),
        "controllers": {name: controller_stats(name, per[name]) for name in TASKS},
        "paired_hybrid_minus_ibvs": paired_stats(records, seeds),
        "runs": [run_row(records[(n, s)]) for s in seeds for n in TASKS if (n, s) in records],
        "episode_commits": sorted({str(r.get("git_commit", "not recorded")) for r in records.values()}),
    }
    return to_jsonable(summary)


def _f(x, spec: str = ".1f") -> str:
    return "-" if t3.is_nan(x) else format(x, spec)


def _q(q: dict, spec: str = ".1f", total: int | None = None) -> str:
    """median [q25, q75], with the count when it is below `total` and the number of runs
    held at their last value when there are any."""
    if not q or q.get("n", 0) == 0:
        return "-"
    text = f"{_f(q['median'], spec)} [{_f(q['q25'], spec)}, {_f(q['q75'], spec)}]"
    notes = [f"n={q['n']}"] if total is not None and q["n"] < total else []
    notes += [f"{q['held']} held"] if q.get("held") else []
    return text + (f" ({', '.join(notes)})" if notes else "")


def _seed_range(seeds: list[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]} ({len(seeds)})" if len(seeds) > 1 else f"{seeds[0]} (1)"
    return ", ".join(map(str, seeds)) + f" ({len(seeds)})"


def _header_lines(s: dict) -> list[str]:
    h, e = s["header"], s["episodes"]
    m = h["machine"]
    lines = ["# Table 3 over seeds (Section 6.3)", "",
             f"- date: {h['date_utc']}",
             f"- machine: {m['node']}, {m['processor']}, {m['cpu_count']} CPUs, Python "
             f"{m['python']}, MUJOCO_GL={m['mujoco_gl']}",
             f"- git commit: {h['git_commit']} (summary written); episodes ran at: "
             + ", ".join(s.get("episode_commits") or ["-"]),
             f"- seeds: {_seed_range(h['seeds'])}",
             "- tasks: " + ", ".join(f"`{t}`" for t in h["tasks"].values())]
    if h["overrides"] or h["max_iterations_override"] is not None:
        extra = [f"`--set {o}`" for o in h["overrides"]]
        if h["max_iterations_override"] is not None:
            extra.append(f"`--max-iterations {h['max_iterations_override']}`")
        lines.append("- overrides for both tasks: " + ", ".join(extra))
    lines.append(f"- episodes: {e['finished']} of {e['expected']} "
                 f"({e['errors']} errors; episode wall time summed {e['wall_time_s_sum'] / 60:.1f} min)")
    if e["partial"]:
        why = " (interrupted)" if e["interrupted"] else ""
        lines.append(f"- **partial: {e['finished']} of {e['expected']} episodes**{why}; "
                     "run the same command to complete it")
    if e["out_of_date_files"]:
        lines.append(f"- {e['out_of_date_files']} episode files from other settings (digest "
                     "differs) are left out")
    return lines + [""]


def _table3_lines(s: dict) -> list[str]:
    c = s["controllers"]
    lines = ["## Table 3: error norm [px]", "",
             "Median [q25, q75] over seeds beside the paper's value (one run each in the paper). "
             + s["rules"]["hold"], "",
             "| iteration | " + " | ".join(f"{n} sim | {n} paper" for n in c) + " |",
             "|---|" + "---|---|" * len(c)]
    for key in [*map(str, s["iterations"]), "final"]:
        row = [key]
        for st in c.values():
            row += [_q(st["table3"][key], total=st["runs"]), _f(st["paper_table3"][key])]
        lines.append("| " + " | ".join(row) + " |")
    return lines + ["", "![error norm over seeds](table3.png)", ""]


def _convergence_lines(s: dict) -> list[str]:
    c = s["controllers"]
    lines = ["## Iterations to converge and camera path", "",
             "Iterations over the converged runs only; path length over all runs.", "",
             "| controller | converged | iterations, median [IQR] | paper | path length [m] | "
             f"{CROSS_LEVEL_PX:.0f} px crossing, median [IQR] | crossed |",
             "|---|---|---|---|---|---|---|"]
    for name, st in c.items():
        lines.append(f"| {name} | {st['converged']} of {st['runs']} | "
                     f"{_q(st['iterations_to_converge'], '.0f')} | {st['paper_iterations']} | "
                     f"{_q(st['camera_path_length_m'], '.3f')} | "
                     f"{_q(st['crossing_iteration'], '.0f')} | {st['crossed']} of {st['runs']} |")
    p = s["paired_hybrid_minus_ibvs"]
    lines += ["", f"Paired per seed, hybrid - IBVS ({p['seeds']} seeds with both runs):", "",
              "| quantity | pairs | difference, median [IQR] | hybrid lower on |",
              "|---|---|---|---|"]
    for label, key, fmt in (("iterations to converge (both converged)", "iterations_to_converge", ".0f"),
                             ("camera path length [m]", "camera_path_length_m", ".3f"),
                             (f"{CROSS_LEVEL_PX:.0f} px crossing (both crossed)", "crossing_iteration", ".0f")):
        d = p[key]
        lines.append(f"| {label} | {d['n']} | {_q(d, fmt)} | {d['a_lower']} of {d['n']} |")
    return lines + ["", s["rules"]["crossing"], ""]


def _runs_lines(s: dict) -> list[str]:
    lines = ["## Per run", "",
             "| seed | controller | status | iterations | final error [px] | path [m] | "
             "crossing | step 1 end | RL active | final pos. error [m] | final orient. error [deg] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in s["runs"]:
        lines.append(
            f"| {r['seed']} | {r['controller']} | {r['status']} | {_f(r['iterations'], 'd')} | "
            f"{_f(r['final_error_norm_px'])} | {_f(r['camera_path_length_m'], '.3f')} | "
            f"{_f(r['crossing_iteration'], '.0f')} | {_f(r['step1_end_iteration'], 'd')} | "
            f"{_f(r['rl_active_fraction'], '.2f')} | {_f(r['final_position_error_m'], '.4f')} | "
            f"{_f(r['final_orientation_error_deg'], '.2f')} |")
    errors = [r for r in s["runs"] if r["status"] == "error"]
    if errors:
        lines += ["", "### Errors", ""]
        lines += [f"- {r['controller']} seed {r['seed']}: {r['error']}" for r in errors]
    return lines + [""]


def render_markdown(summary: dict) -> str:
    """report.md from the summary dict (`build_summary`)."""
    return "\n".join(_header_lines(summary) + _table3_lines(summary)
                     + _convergence_lines(summary) + _runs_lines(summary))


def render_figure(summary: dict, path: Path) -> Path:
    """table3.png: median and IQR band per controller, the paper's Table 3 (and final point)
    as markers."""
    from vsrl.telemetry.plots import make_band_figure

    bands, paper = {}, {}
    for name, st in summary["controllers"].items():
        b = {k: t3.as_curve(v) for k, v in st["band"].items()}
        bands[name] = (np.arange(1, len(b["median"]) + 1), b["q25"], b["median"], b["q75"])
        paper[name] = ((*PAPER_ITERATIONS, PAPER_FINAL[name][1]), (*PAPER_TABLE3[name], PAPER_FINAL[name][0]))
    n = len(summary["header"]["seeds"])
    e = summary["episodes"]
    partial = f", partial: {e['finished']} of {e['expected']} episodes" if e["partial"] else ""
    tasks = " vs ".join(Path(t).stem for t in summary["header"]["tasks"].values())
    return make_band_figure(bands, paper, path,
                            title=f"Table 3 ({tasks}) over {n} seeds: median and IQR{partial}",
                            levels={"30 px stop (controller.tolerance_px)": 30.0, f"{CROSS_LEVEL_PX:.0f} px crossing level": CROSS_LEVEL_PX})


def _write_png_atomic(path: Path, render) -> Path:
    """`render(tmp)` draws a PNG into a temporary file beside `path`, which then replaces
    `path` atomically (the plotting helper takes a path, not a file)."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.png")
    try:
        render(tmp)
        data = tmp.read_bytes()
        atomic_write(path, lambda f: f.write(data))
    finally:
        tmp.unlink(missing_ok=True)
    return path


def replot(out: Path, png: Path | None = None) -> Path:
    """Redraw the figure (default OUT/table3.png) from OUT/results.json alone: no episode,
    no report. ReportError when OUT holds no results.json."""
    source = Path(out) / "results.json"
    try:
        summary = json.loads(source.read_text())
    except (OSError, ValueError) as err:
        raise ReportError(f"{source}: cannot read a Table 3 summary to draw ({err})") from None
    png = Path(png) if png is not None else Path(out) / "table3.png"
    return _write_png_atomic(png, lambda tmp: render_figure(summary, tmp))


def write_outputs(summary: dict, out: Path) -> None:
    """OUT/results.json, OUT/table3.png and OUT/report.md, each written atomically."""
    write_json_atomic(out / "results.json", summary)
    _write_png_atomic(out / "table3.png", lambda tmp: render_figure(summary, tmp))
    write_text_atomic(out / "report.md", render_markdown(summary))


# --------------------------------------------------------------------------------------------
# The study's entry point.


def run_table3(seeds: Sequence[int], *, workers: int = 1, out: Path,
               max_iterations: int | None = None, overrides: Sequence[str] = (),
               summarize_only: bool = False, retry_errors: bool = False,
               progress: bool = False, backend: str = "local",
               ray_address: str | None = None) -> dict:
    """Run (or resume) the Section 6.3 pair on `seeds` and write OUT/report.md, results.json
    and table3.png; returns the summary (the content of results.json).

    Raises ReportError for no or repeated seeds, workers < 1 or an unusable `out`, and
    ConfigError for a bad override. With `summarize_only`, nothing runs. `retry_errors` runs
    episodes stored as "error" again. A stop signal (Ctrl-C, SIGTERM) ends the running
    episodes, keeps the finished ones and still writes the (partial) report.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ReportError("need at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ReportError(f"seeds repeat: {seeds}")
    if workers < 1:
        raise ReportError(f"workers must be >= 1, got {workers}")
    if max_iterations is not None and max_iterations < 1:
        raise ReportError(f"max iterations must be >= 1, got {max_iterations}")
    if backend not in ("local", "ray"):
        raise ReportError(f"backend must be 'local' or 'ray', got {backend!r}")
    out = Path(out)
    jobs = make_jobs(seeds, overrides, max_iterations)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReportError(f"cannot create the output folder {out}: {err}") from None
    interrupted = False
    if not summarize_only:
        todo = runner.pending(jobs, out, retry_errors)
        if progress:
            print(f"table3: {len(jobs)} episodes, {len(jobs) - len(todo)} already done, "
                  f"{len(todo)} to run on {backend} x {workers}; out {out}", file=sys.stderr)
        try:
            interrupted = runner.run_jobs(todo, out, backend=backend, workers=workers,
                                          ray_address=ray_address, progress=progress,
                                          desc="table3")
        except KeyboardInterrupt:  # the second signal: keep what is on disk, still summarise
            interrupted = True
    records, stale = stored_records(jobs, out)
    summary = build_summary(records, jobs, header(seeds, overrides, max_iterations),
                            stale=stale, interrupted=interrupted)
    write_outputs(summary, out)
    return summary
