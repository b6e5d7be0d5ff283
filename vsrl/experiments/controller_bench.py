"""The controller bench: every controller kind over the same starts and disturbances.

`python -m vsrl.report controllers [--seeds N] [--backend local|ray] [--workers W] [--out DIR]
[--policy NAME=PATH ...] [--max-iterations K] [--only NAME ...] [--pixels] [--set KEY=VALUE ...]`
(also `python -m vsrl.bench controllers`, its older name).

A study of the experiment engine: the episodes are the points of a sweep (`bench_sweep`), run
by `vsrl.experiments.runner` (local pool or Ray, resumable results.jsonl, progress, stop
signals) like any sweep's.

Start sets: Table 1's start, Table 2's (run seed 0), and N starts around each, "table1_near"
and "table2_near": the start distributions of tasks/table1_near.toml and tasks/table2_near.toml
(uniform within +-5 cm per axis and +-5 deg per roll/pitch/yaw angle), start i drawn by the
environment itself from run seed i = 1..N (docs/starts.md), so a bench episode starts where
`vsrl run tasks/table1_near.toml --seed i` does. The starts drawn are recorded with each episode
(start_xyz_o, start_rpy_deg_o, start_attempts) and written to OUT/starts.json. Disturbances: none (tolerance 1 px), and Section 6.3's (noise
sigma 10 px, the calibration error, PnP depths times 0.3; tolerance 30 px, as tasks/6_3_*.toml). Each
episode runs `vsrl.experiments.worker.run_point` (the one episode loop) on the arm with the exact
projection of the four points plus the pixel noise (no render, as the robustness sweep:
`--pixels` renders instead).

Controllers (`CONTROLLERS`): IBVS with the current / desired / mean interaction matrix, IBVS
with an adaptive gain, PBVS, the hybrid with Q-learning and with SARSA, and trained policies
(`--policy dqn=policies/dqn.json`: `controller.kind = "policy"`). A controller whose kind is
not registered in `vsrl.servo.registry`, or a policy without a file, is left out and listed.

Outputs in OUT (default logs/bench/controllers): results.jsonl (one record per episode,
resumable: a finished episode is not run again), starts.json, controllers.md (one table per
disturbance: success rate, iterations median [IQR] over the successes, final position /
orientation error, camera path length, fewest visible points, halts) and controllers.png
(`figure`). `--replot` runs nothing and redraws only OUT/controllers.png from OUT/results.jsonl.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import difflib
import sys
import tomllib
from pathlib import Path

import numpy as np

from vsrl.util.atomic_files import atomic_write, write_json_atomic, write_text_atomic

from .spec import Point, Sweep, override

REPO_ROOT = Path(__file__).resolve().parents[2]
BASE_TASK = REPO_ROOT / "tasks" / "6_1_1_ideal_qlearning.toml"

#: name -> config overrides; the kind must be registered in vsrl.servo.registry.
CONTROLLERS: dict[str, list[str]] = {
    "ibvs_current": ['controller.kind="ibvs"', 'ibvs.interaction="current"'],
    "ibvs_desired": ['controller.kind="ibvs"', 'ibvs.interaction="desired"'],
    "ibvs_mean": ['controller.kind="ibvs"', 'ibvs.interaction="mean"'],
    # ViSP-style: 0.008 per iteration far away (Table 1's gain), 5x that near the goal.
    "ibvs_adaptive": ['controller.kind="ibvs"',
                      "ibvs.adaptive={lam_0 = 0.04, lam_inf = 0.008, slope = 0.0001}"],
    "pbvs": ['controller.kind="pbvs"'],
    "hybrid_q_learning": ['controller.kind="hybrid"', 'rl.algorithm="q_learning"'],
    "hybrid_sarsa": ['controller.kind="hybrid"', 'rl.algorithm="sarsa"'],
}

#: The shipped learned controllers (issue 24.4, docs/learned_controllers.md): name -> policy
#: file, benched as `--policy NAME=PATH` would (left out and listed while a file is missing).
#: residual_base is the residual's ablation: its base (adaptive IBVS on all four points, the
#: centring rotation before) with a zero correction.
POLICIES: dict[str, str] = {
    "residual_base": "policies/residual_base.json",
    "residual_ibvs": "policies/residual_ibvs.json",
    "gain_ibvs": "policies/gain_ibvs.json",
    "end_to_end": "policies/end_to_end.json",
    "residual_learned_fallback": "policies/residual_learned_fallback.json",
    "gain_ibvs_arm": "policies/gain_ibvs_arm.json",
}

#: Section 6's starts (paper frame o): position [m], roll/pitch/yaw [deg].
STARTS = {"table1": ((0.688, -0.7, -0.5), (5.0, -5.0, 5.0)),
          "table2": ((0.6, -0.41, -0.5), (5.0, 40.0, -5.0))}
#: The tasks whose [start] distribution gives the "<table>_near" sets.
NEAR_TASKS = {"table1": REPO_ROOT / "tasks" / "table1_near.toml",
              "table2": REPO_ROOT / "tasks" / "table2_near.toml"}
#: The summary keys of the start each episode used (vsrl.servo.task_run.start_record).
START_KEYS = ("start_distribution", "start_xyz_o", "start_rpy_deg_o", "start_attempts")

DISTURBANCES: dict[str, list[str]] = {
    "none": ["controller.tolerance_px=1.0"],
    # as tasks/6_3_*.toml: depths from PnP on the measured points, scaled by 0.3
    "6.3": ["disturbances.noise_sigma_px=10.0", "disturbances.calibration=[1.05, 0.95, 1.10, 0.90]",
            'depth.mode="pnp"', "depth.factor=0.3", "controller.tolerance_px=30.0"],
}
HALTS = ("joint_limit_halt", "singularity_halt")


def _flat_overrides(prefix: str, table: dict) -> list[str]:
    """`key=value` overrides of every leaf of a TOML table (nested tables as dotted keys)."""
    out = []
    for key, value in table.items():
        if isinstance(value, dict):
            out += _flat_overrides(f"{prefix}.{key}", value)
        else:
            out.append(override(f"{prefix}.{key}", value))
    return out


def start_sets(n: int) -> dict[str, list[tuple[int, list[str]]]]:
    """Start sets: set name -> [(run seed, start overrides)]. Each paper start alone (seed 0,
    no distribution), and "<table>_near": seeds 1..n with the [start] section of
    ``NEAR_TASKS[table]`` (its pose and distribution), so the environment draws start i from
    seed i."""
    sets: dict[str, list] = {}
    for name, (pos, rpy) in STARTS.items():
        sets[name] = [(0, [override("start.position", list(pos)), override("start.rpy_deg", list(rpy)),
                           'start.distribution="none"'])]
    for name, path in NEAR_TASKS.items():
        start = tomllib.loads(path.read_text()).get("start", {})
        ov = _flat_overrides("start", start)
        sets[f"{name}_near"] = [(seed, ov) for seed in range(1, n + 1)]
    return sets


def drawn_starts(records: list[dict], sets: dict) -> dict:
    """starts.json from the episodes' records: per set, the start of each seed as the
    environment drew it (position [m], roll/pitch/yaw [deg], rounded to 1e-6; None if no
    episode of that seed recorded one), and whether every controller and disturbance saw the
    same start for the same seed (they must: the start has its own seed stream)."""
    seen: dict[tuple, set] = {}
    for r in records:
        if r.get("start_xyz_o") is None:
            continue
        lab = r["labels"]
        pose = (tuple(round(float(x), 6) for x in r["start_xyz_o"]),
                tuple(round(float(x), 6) for x in r["start_rpy_deg_o"]))
        seen.setdefault((lab["start_set"], int(lab["start"])), set()).add(pose)
    out_sets, seeds, consistent = {}, {}, True
    for name, members in sets.items():
        out_sets[name], seeds[name] = [], []
        for seed, _ in members:
            poses = seen.get((name, seed), set())
            consistent &= len(poses) <= 1
            pose = min(poses) if poses else None
            out_sets[name].append(None if pose is None else [list(pose[0]), list(pose[1])])
            seeds[name].append(seed)
    return {"seeds": seeds, "sets": out_sets, "same_start_per_seed": bool(consistent),
            "near_tasks": {f"{k}_near": str(p.relative_to(REPO_ROOT)) for k, p in NEAR_TASKS.items()}}


def available_controllers(policies: dict[str, str], only: list[str] | None = None):
    """(name -> overrides) of the controllers that can run here, and (name, why) of the rest."""
    from vsrl.servo import registry as controllers

    chosen, skipped = {}, []
    table = dict(CONTROLLERS)
    policies = {**POLICIES, **policies}
    for name, path in policies.items():
        table[name] = ['controller.kind="policy"', override("controller.policy", str(path))]
    for name in only or ():
        if name not in table:
            close = difflib.get_close_matches(name, list(table), n=1, cutoff=0.6)
            skipped.append((name, "unknown controller" + (f"; did you mean {close[0]!r}?" if close else "")
                            + f" (known: {', '.join(table)})"))
    for name, ov in table.items():
        if only and name not in only:
            continue
        kind = ov[0].split("=", 1)[1].strip('"')
        if kind not in controllers.KINDS:
            skipped.append((name, f"controller kind {kind!r} is not registered"))
        elif kind == "policy" and not (REPO_ROOT / policies[name]).is_file():
            skipped.append((name, f"policy file {policies[name]} not found"))
        else:
            chosen[name] = ov
    return chosen, skipped


def make_points(ctrls: dict[str, list[str]], starts: dict, *, max_iterations: int,
                pixels: bool, extra: list[str] = ()) -> list[Point]:
    common = [f"controller.max_iterations={max_iterations}", 'run.rerun="off"', "run.figures=false",
              f'features.source="{"pixels" if pixels else "exact"}"']
    points = []
    for dist, dist_ov in DISTURBANCES.items():
        for set_name, members in starts.items():
            for seed, start_ov in members:
                for name, ov in ctrls.items():
                    labels = {"controller": name, "start_set": set_name, "start": seed, "disturbance": dist}
                    ovs = (*common, *ov, *dist_ov, *start_ov, f"run.seed={seed}", *extra)
                    points.append(Point(labels=labels, task=str(BASE_TASK.relative_to(REPO_ROOT)),
                                        overrides=tuple(ovs)))
    return points


def bench_sweep(points: list[Point]) -> Sweep:
    """The bench as a sweep of the engine: its points over the base task, which resolves in
    the repository root whatever the CWD."""
    return Sweep(name="controllers", source=REPO_ROOT / "controllers", task=str(BASE_TASK.relative_to(REPO_ROOT)),
                 mode="grid", points=points, axes=["controller", "start_set", "start", "disturbance"])


# -- statistics and outputs --------------------------------------------------------------------
def _median_iqr(values) -> tuple[float, float, float]:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return (np.nan, np.nan, np.nan)
    return tuple(float(x) for x in np.percentile(v, [50, 25, 75]))


def group(records: list[dict]) -> dict:
    """(disturbance, start_set, controller) -> metrics over its episodes."""
    cells: dict[tuple, list[dict]] = {}
    for r in records:
        lab = r["labels"]
        cells.setdefault((lab["disturbance"], lab["start_set"], lab["controller"]), []).append(r)
    out = {}
    for key, rs in cells.items():
        ok = [r for r in rs if r.get("converged")]
        out[key] = {
            "n": len(rs), "success": len(ok),
            "iterations": _median_iqr([r.get("iterations") for r in ok]),
            "position_mm": _median_iqr([1e3 * r["final_position_error_m"] for r in rs
                                        if r.get("final_position_error_m") is not None])[0],
            "orientation_deg": _median_iqr([r.get("final_orientation_error_deg") for r in rs])[0],
            "path_m": _median_iqr([r.get("camera_path_length_m") for r in ok])[0],
            "min_visible": min((r.get("min_visible_features") for r in rs
                                if r.get("min_visible_features") is not None), default=None),
            "halts": sum(r.get("status") in HALTS for r in rs),
            "errors": sum(r.get("status") == "error" for r in rs),
        }
    return out


def _f(x, spec="{:.0f}") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else spec.format(x)


def markdown(records: list[dict], *, starts: dict, skipped, meta: dict) -> str:
    stats = group(records)
    ctrl_order = list(dict.fromkeys(r["labels"]["controller"] for r in records))
    set_order = list(starts)
    lines = [f"# Controller bench ({meta['date']})", "",
             f"`{meta['command']}` — {meta['machine']}; "
             f"commit {meta['commit']}; {len(records)} episodes; features: {meta['features']}; "
             f"iteration budget {meta['max_iterations']}.", "",
             "Start sets: `table1`, `table2` (the paper's starts) and `*_near` "
             f"({meta['seeds']} starts within +-5 cm and +-5 deg of each, drawn by the environment "
             "from run seeds 1.."
             f"{meta['seeds']} of tasks/table1_near.toml's and tasks/table2_near.toml's start "
             "distributions, listed in starts.json). Success = converged (error norm under "
             "1 px without disturbance, 30 px under 6.3's). Iterations: median [IQR] over the "
             "successes; errors: median final position / orientation error over all episodes; "
             "path: median camera path length of the successes; min vis: fewest points in view "
             "in any episode; halts: joint-limit or singularity halts.", ""]
    lines += ["## Success over all starts", "",
              "| controller | " + " | ".join(f"{d}: Table 1 sets | {d}: Table 2 sets" for d in DISTURBANCES) + " |",
              "|---|" + "---|" * (2 * len(DISTURBANCES))]
    for c in ctrl_order:
        row = []
        for dist in DISTURBANCES:
            for table in ("table1", "table2"):
                cells = [stats[k] for k in stats if k[0] == dist and k[2] == c and k[1].startswith(table)]
                n, ok = sum(x["n"] for x in cells), sum(x["success"] for x in cells)
                row.append(f"{ok}/{n}" if n else "-")
        lines.append(f"| {c} | " + " | ".join(row) + " |")
    lines.append("")
    for dist in DISTURBANCES:
        lines += [f"## Disturbance: {dist}", "",
                  "| controller | start set | success | iterations | pos. error mm | orient. error deg "
                  "| path m | min vis | halts |", "|---|---|---|---|---|---|---|---|---|"]
        for c in ctrl_order:
            for s in set_order:
                st = stats.get((dist, s, c))
                if st is None:
                    continue
                med, q1, q3 = st["iterations"]
                its = "-" if not np.isfinite(med) else f"{med:.0f} [{q1:.0f}, {q3:.0f}]"
                err = f" ({st['errors']} errors)" if st["errors"] else ""
                lines.append(f"| {c} | {s} | {st['success']}/{st['n']}{err} | {its} | "
                             f"{_f(st['position_mm'], '{:.1f}')} | {_f(st['orientation_deg'], '{:.2f}')} | "
                             f"{_f(st['path_m'], '{:.3f}')} | {_f(st['min_visible'])} | {st['halts']} |")
        lines.append("")
    if skipped:
        lines += ["Not run: " + "; ".join(f"{n} ({why})" for n, why in skipped) + ".", ""]
    return "\n".join(lines)


#: What each disturbance's panel title says (DISTURBANCES' overrides, in words).
DISTURBANCE_TITLES = {"none": "no disturbance, tolerance 1 px",
                      "6.3": "Section 6.3: noise 10 px, calibration error, PnP depth x 0.3; tolerance 30 px"}


def set_order(records: list[dict]) -> list[str]:
    """The start sets present in `records`: the paper's starts, then their "_near" sets, then
    any others sorted."""
    present = {r["labels"]["start_set"] for r in records}
    known = [*STARTS, *(f"{k}_near" for k in NEAR_TASKS)]
    return [s for s in known if s in present] + sorted(present - set(known))


def figure(records: list[dict], starts, path: Path) -> Path:
    """Write controllers.png (`figure_of`) to ``path``; returns it."""
    from .figure import plt

    fig = figure_of(records, starts)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)
    return path


def figure_of(records: list[dict], starts):
    """The controllers.png figure: per disturbance, the success rate [%] and the iterations to
    converge (median, IQR over the successes) of every controller on every start set (the
    order of ``starts``). A controller with no success shows an "x" at 0; a median over fewer
    than `figure.FEW` successes of a larger set is faded and hatched with its count k/n
    (`vsrl.experiments.figure`)."""
    from . import figure as bars

    plt = bars.plt
    stats = group(records)
    ctrls = list(dict.fromkeys(r["labels"]["controller"] for r in records))
    sets = list(starts)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(2, len(DISTURBANCES), figsize=(7.5 * len(DISTURBANCES), 8.2), squeeze=False)
    width = 0.8 / max(1, len(sets))
    x = np.arange(len(ctrls))
    for col, dist in enumerate(DISTURBANCES):
        for j, s in enumerate(sets):
            cells = [stats.get((dist, s, c)) for c in ctrls]
            n = [0 if st is None else st["n"] for st in cells]
            k = [0 if st is None else st["success"] for st in cells]
            its = [(np.nan,) * 3 if st is None else st["iterations"] for st in cells]
            med = np.array([t[0] for t in its])
            spread = np.array([[t[0] - t[1] for t in its], [t[2] - t[0] for t in its]])
            c = colors[j % len(colors)]
            bars.rate_bars(axes[0, col], x + j * width, k, n, width, c, label=s)
            bars.median_bars(axes[1, col], x + j * width, med, k, n, width, c, spread=spread)
        for row, (title, ylabel) in enumerate((("success rate", "success [%]"),
                                               ("iterations to converge (median, IQR)",
                                                "iterations to converge\n(1 iteration = 1 s)"))):
            ax = axes[row, col]
            ax.set_title(f"{title}\n{DISTURBANCE_TITLES.get(dist, 'disturbance ' + dist)}", fontsize=10)
            ax.set_xticks(x + width * (len(sets) - 1) / 2, ctrls, rotation=35, ha="right", fontsize=8)
            ax.set_xlim(-0.5 + width / 2, len(ctrls) - 0.5 + width * (len(sets) - 0.5))
            ax.set_ylabel(ylabel)
            ax.set_xlabel("controller")
            ax.grid(axis="y", alpha=0.3)
        axes[0, col].set_ylim(0, 105)
        bars.headroom(axes[1, col])
    handles, labels = axes[0, 0].get_legend_handles_labels()
    keys = bars.key_handles()
    fig.legend(handles + keys, [f"start set {h}" for h in labels] + [h.get_label() for h in keys],
               loc="upper left", bbox_to_anchor=(0.01, 1 - 0.32 / fig.get_figheight()),
               ncol=len(sets) + 2, fontsize=8)
    fig.suptitle(f"Controller bench: {len(records)} episodes on {BASE_TASK.stem} "
                 "(UR5, exact projection + pixel noise)", x=0.01, ha="left", va="top",
                 y=1 - 0.08 / fig.get_figheight(), fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / fig.get_figheight()))
    return fig


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.bench controllers",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=20,
                   help="starts drawn around each paper start (run seeds 1..N of tasks/table*_near.toml)")
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=REPO_ROOT / "logs" / "bench" / "controllers")
    p.add_argument("--policy", action="append", default=[], metavar="NAME=PATH",
                   help="a trained policy (vsrl.train) to bench as NAME")
    p.add_argument("--only", action="append", default=[], metavar="NAME", help="bench only these controllers")
    p.add_argument("--max-iterations", type=int, default=4000)
    p.add_argument("--pixels", action="store_true", help="rendered features instead of the exact projection")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a config override for every episode (after the bench's own)")
    p.add_argument("--replot", action="store_true",
                   help="run nothing, write no table: only redraw OUT/controllers.png from OUT/results.jsonl")
    p.add_argument("--quiet", action="store_true")
    return p.parse_args(argv)


def main(argv=None) -> int:
    from vsrl.util.provenance import git_commit, machine

    from . import results as res
    from . import runner

    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if args.replot:
        records = res.read_records(args.out)
        if not records:
            print(f"error: {args.out} holds no results.jsonl records to draw", file=sys.stderr)
            return 2
        print(f"figure: {figure(records, set_order(records), args.out / 'controllers.png')}")
        return 0
    if args.seeds < 0 or args.workers < 1 or args.max_iterations < 1:
        print("error: --seeds must be >= 0, --workers and --max-iterations >= 1", file=sys.stderr)
        return 2
    policies = {}
    for item in args.policy:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            print(f"error: --policy {item!r} is not NAME=PATH", file=sys.stderr)
            return 2
        full = Path(path).resolve()
        # inside the repository: a relative path, so the episode ids do not depend on the clone
        policies[name] = str(full.relative_to(REPO_ROOT)) if full.is_relative_to(REPO_ROOT) else str(full)
    import vsrl.sim  # noqa: F401 - the renderer's environment, inherited by the workers and stated in the header
    ctrls, skipped = available_controllers(policies, args.only or None)
    unknown = [f"--only {n}: {why}" for n, why in skipped if why.startswith("unknown controller")]
    if unknown:
        print("error: " + "\n  ".join(unknown), file=sys.stderr)
        return 2
    if not ctrls:
        print("error: no controller to bench" + "".join(f"\n  {n}: {w}" for n, w in skipped), file=sys.stderr)
        return 2
    starts = start_sets(args.seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    points = make_points(ctrls, starts, max_iterations=args.max_iterations, pixels=args.pixels,
                         extra=args.overrides)
    jobs = runner.make_jobs(bench_sweep(points), points, summary_keys=list(START_KEYS))
    ids = {j["id"] for j in jobs}
    # An episode that raised is run again (the bench's numbers must not miss one).
    todo = runner.pending(jobs, args.out, retry_errors=True)
    code = 0
    try:
        if runner.run_jobs(todo, args.out, backend=args.backend, workers=args.workers,
                           progress=not args.quiet, desc="controllers"):
            code = 130
    except KeyboardInterrupt:  # a second signal: no waiting for the running episodes
        code = 130
    if code:
        print("\ninterrupted: finished episodes are saved; the same command resumes", file=sys.stderr)
    records = [r for r in res.read_records(args.out) if r["id"] in ids]
    write_json_atomic(args.out / "starts.json", drawn_starts(records, starts))
    meta = {"command": "python -m vsrl.bench controllers " + " ".join(argv),
            "date": _dt.date.today().isoformat(), "machine": machine(), "commit": git_commit(),
            "seeds": args.seeds, "max_iterations": args.max_iterations,
            "features": "rendered pixels" if args.pixels else "exact projection + pixel noise"}
    write_text_atomic(args.out / "controllers.md", markdown(records, starts=starts, skipped=skipped, meta=meta))
    if records:
        figure(records, starts, args.out / "controllers.png")
    if not args.quiet:
        print(f"{len(records)} episodes; table: {args.out / 'controllers.md'}")
    return code
