"""Table 3 of the paper, reproduced: `python -m vsrl.report [--out DIR] [--seed N]`.

Runs the Section 6.3 pair (tasks/6_3_hybrid.toml and tasks/6_3_ibvs.toml) headless, then
writes `report.md` (error norm at the paper's iterations for both controllers beside the
paper's own numbers, and the iterations each needed) and `table3.png`.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
from pathlib import Path

from vsrl import run as runner

# Table 3 of the paper: error norm [px] at these iterations, and the final one.
PAPER_ITERATIONS = (1, 10, 50, 100, 150, 200, 350, 400, 500, 600)
PAPER_TABLE3 = {
    "hybrid": (403.7609, 273.9805, 213.1674, 215.5603, 207.8240, 202.9533, 110.3929, 94.1564,
               69.0146, 80.4814),
    "ibvs": (403.7609, 308.0754, 244.9577, 273.1588, 260.7672, 235.5450, 164.3518, 146.0785,
             116.3632, 93.6269),
}
PAPER_FINAL = {"hybrid": (28.2320, 843), "ibvs": (29.9702, 1189)}
TASKS = {"hybrid": "tasks/6_3_hybrid.toml", "ibvs": "tasks/6_3_ibvs.toml"}


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.1f}"


def write_report(results: dict, out: Path) -> Path:
    lines = ["# Table 3 reproduced (Section 6.3)", "",
             f"Generated {_dt.datetime.now().isoformat(timespec='seconds')}; tasks "
             + ", ".join(f"`{t}`" for t in TASKS.values()) + ".", "",
             "Error norm of the features [px] at the paper's iterations (sim = this run, "
             "paper = Table 3).", "",
             "| iteration | " + " | ".join(f"{n} sim | {n} paper" for n in results) + " |",
             "|---|" + "---|---|" * len(results)]
    for j, it in enumerate(PAPER_ITERATIONS):
        row = [str(it)]
        for name, s in results.items():
            row += [_fmt(s["error_norm_at_iterations"].get(str(it))), f"{PAPER_TABLE3[name][j]:.1f}"]
        lines.append("| " + " | ".join(row) + " |")
    row = ["final"]
    for name, s in results.items():
        row += [_fmt(s["final_error_norm_px"]), f"{PAPER_FINAL[name][0]:.1f}"]
    lines.append("| " + " | ".join(row) + " |")
    lines += ["", "| controller | status | iterations (sim) | iterations (paper) | path length [m] | "
              "RL active | final position error [m] | final orientation error [deg] |",
              "|---|---|---|---|---|---|---|---|"]
    for name, s in results.items():
        lines.append(f"| {name} | {s['status']} | {s['iterations']} | {PAPER_FINAL[name][1]} | "
                     f"{s['camera_path_length_m']:.3f} | {s['rl_active_fraction']:.2f} | "
                     f"{s['final_position_error_m']:.4f} | {s['final_orientation_error_deg']:.2f} |")
    lines += ["", "![error norm](table3.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsrl.report", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="output folder (default logs/report/<timestamp>)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--max-iterations", type=int, default=None)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    out = args.out or runner.REPO_ROOT / "logs" / "report" / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    results, curves = {}, {}
    for name, task in TASKS.items():
        run_argv = [str(runner.REPO_ROOT / task), "--out", str(out / name), "--rerun", "off"]
        if args.seed is not None:
            run_argv += ["--seed", str(args.seed)]
        if args.max_iterations is not None:
            run_argv += ["--max-iterations", str(args.max_iterations)]
        code = runner.main(run_argv)
        if code not in (runner.EXIT_CONVERGED, runner.EXIT_NOT_CONVERGED):
            return code
        results[name] = json.loads((out / name / "summary.json").read_text())
        from vsrl.telemetry import read_csv

        arrays = read_csv(out / name / "trajectory.csv").arrays()
        curves[name] = (arrays["iteration"], arrays["error_norm"])
    from vsrl.telemetry.plots import make_comparison_figure

    make_comparison_figure(curves, {n: (PAPER_ITERATIONS, PAPER_TABLE3[n]) for n in curves},
                           out / "table3.png")
    path = write_report(results, out)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
