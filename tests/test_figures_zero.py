"""Bar figures show zero as zero and a thin median as thin: the controller bench's figure and
a sweep's summary.png, drawn from hand-made records (no episode runs), and the --replot paths
that redraw the committed figures from their records."""

from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest
from matplotlib.patches import Rectangle

from vsrl.experiments import controller_bench as bench
from vsrl.experiments import figure as bars

_close = matplotlib.pyplot.close  # the real one: tests below replace it to keep a figure open


def _record(ctrl: str, start_set: str, seed: int, dist: str, converged: bool, iterations: int = 500):
    return {"id": f"{ctrl}-{start_set}-{seed}-{dist}", "status": "converged" if converged else "max_iterations",
            "converged": converged, "iterations": iterations,
            "labels": {"controller": ctrl, "start_set": start_set, "start": seed, "disturbance": dist}}


def _bench_records():
    """"never": no success anywhere; "once": 1 success of 20 near starts (at 3000 iterations);
    "always": every start converges."""
    out = []
    for dist in bench.DISTURBANCES:
        for ctrl in ("never", "once", "always"):
            out.append(_record(ctrl, "table1", 0, dist, ctrl == "always", 700))
            for seed in range(1, 21):
                ok = ctrl == "always" or (ctrl == "once" and seed == 1)
                out.append(_record(ctrl, "table1_near", seed, dist, ok, 3000 if ctrl == "once" else 700))
    return out


@pytest.fixture(scope="module")
def bench_figure():  # drawn once: the tests below only read it
    records = _bench_records()
    fig = bench.figure_of(records, bench.set_order(records))
    yield fig
    matplotlib.pyplot.close(fig)


def _no_success_markers(ax) -> list[tuple[float, float]]:
    return [tuple(xy) for line in ax.get_lines() if line.get_marker() == bars.NO_SUCCESS
            for xy in line.get_xydata()]


def test_bench_figure_labels_its_axes_and_names_the_task(bench_figure):
    assert matplotlib.get_backend().lower() == "agg"
    assert bench.BASE_TASK.stem in bench_figure._suptitle.get_text()
    for ax in bench_figure.axes:
        assert ax.get_ylabel().strip() and ax.get_xlabel().strip() and ax.get_title().strip()
    top, bottom = bench_figure.axes[0], bench_figure.axes[len(bench.DISTURBANCES)]
    assert "[%]" in top.get_ylabel() and "iterations" in bottom.get_ylabel()


def test_a_controller_without_success_gets_a_visible_zero(bench_figure):
    ctrls = ["never", "once", "always"]
    for ax in bench_figure.axes:
        marks = _no_success_markers(ax)
        assert marks and all(y == 0 for _, y in marks)
        # every start set of "never" (x index 0) is marked, and nothing of "always" (index 2)
        assert sum(round(x) == ctrls.index("never") for x, _ in marks) == 2
        assert not any(abs(x - ctrls.index("always")) < 0.45 for x, _ in marks)


def test_one_success_in_twenty_is_hatched_and_counted(bench_figure):
    bottom = bench_figure.axes[len(bench.DISTURBANCES)]
    hatched = [p for p in bottom.patches if isinstance(p, Rectangle) and p.get_hatch()]
    assert len(hatched) == 1 and hatched[0].get_height() == 3000
    assert "1/20" in [t.get_text() for t in bottom.texts]
    # the single table1 run of "always" is its whole set: a full bar, not hatched
    solid = [p for p in bottom.patches if isinstance(p, Rectangle) and not p.get_hatch()
             and p.get_height() == 700]
    assert len(solid) == 2
    assert bottom.get_ylim()[1] > 3000  # the count above the tallest bar stays inside


def test_the_bench_replot_redraws_from_results_without_running(tmp_path, monkeypatch):
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in _bench_records()))
    monkeypatch.setattr(bench, "make_points", lambda *a, **k: pytest.fail("--replot ran episodes"))
    assert bench.main(["--out", str(tmp_path), "--replot"]) == 0
    assert (tmp_path / "controllers.png").read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "controllers.md").exists()
    assert bench.main(["--out", str(tmp_path / "empty"), "--replot"]) == 2


def test_the_sweep_summary_marks_zero_success(tmp_path, monkeypatch):
    records = [{"id": f"{c}{s}", "status": "converged" if c == "a" else "target_lost",
                "converged": c == "a", "iterations": 300,
                "labels": {"controller": c, "noise": "s0", "run.seed": str(s)}}
               for c in ("a", "b") for s in range(3)]
    seen = {}
    monkeypatch.setattr(bars.plt, "close", lambda fig: seen.setdefault("fig", fig))
    bars.summary_figure(records, ["controller", "noise", "run.seed"], tmp_path / "s.png")
    fig = seen["fig"]
    try:
        top, bottom = fig.axes
        assert top.get_ylabel() == "success [%]" and bottom.get_ylabel()
        assert np.allclose([x for x, _ in _no_success_markers(top)], [0.2])  # b, the second bar
        assert len(_no_success_markers(bottom)) == 1
    finally:
        _close(fig)


def test_the_table3_replot_redraws_from_results_json(tmp_path):
    from vsrl.experiments import table3_report as t3

    summary = json.loads((t3.REPO_ROOT / "docs" / "table3" / "results.json").read_text())
    (tmp_path / "results.json").write_text(json.dumps(summary))
    png = t3.replot(tmp_path, tmp_path / "t.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(t3.ReportError, match="results.json"):
        t3.replot(tmp_path / "missing")


def test_training_curves_start_the_success_rate_at_zero_and_name_the_task(tmp_path, monkeypatch):
    from vsrl.rl import recipes
    from vsrl.rl.training import write_episodes

    (tmp_path / "policies").mkdir()
    (tmp_path / "docs" / "bench").mkdir(parents=True)
    (tmp_path / "policies" / "toy.json").write_text(json.dumps(
        {"task": {"name": "learned_toy", "overrides": ['scene.plant="arm"']}, "training": {"status": "done"}}))
    write_episodes(tmp_path / "docs" / "bench" / "learned_toy_episodes.csv",
                   [{"step": 40 * (i + 1), "return": -1.0, "length": 40, "status": "target_lost",
                     "success": False} for i in range(30)])
    seen = {}
    monkeypatch.setattr(matplotlib.pyplot, "close", lambda fig: seen.setdefault("fig", fig))
    png = recipes.replot("toy", root=tmp_path)
    fig = seen["fig"]
    try:
        assert png.read_bytes()[:4] == b"\x89PNG"
        ret, success, length = fig.axes
        assert "learned_toy" in ret.get_title() and "UR5" in ret.get_title()
        lo, hi = success.get_ylim()
        assert lo < 0 and hi >= 100 and "[%]" in success.get_ylabel()  # a 0 % line shows
        assert "0 %" in " ".join(t.get_text() for t in success.texts)
        assert all(ax.get_ylabel().strip() for ax in fig.axes) and "iterations" in length.get_xlabel()
    finally:
        _close(fig)
    with pytest.raises(recipes.BadInput, match="missing"):
        recipes.replot("missing", root=tmp_path)


def test_vector_success_map_marks_failed_bins_and_greys_empty_cells(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from vsrl.bench.vector import SuccessMap, plot_success_map

    rng = np.random.default_rng(0)
    n = 400
    roll = rng.uniform(-40, 40, n)  # no start beyond |roll| 40 of the 70 the axis shows: grey cells
    status = np.where(roll < -20, "no_command", "converged")  # every start below -20 deg fails
    m = SuccessMap([], SimpleNamespace(distance_m=(0.4, 0.9), elevation_deg=(0.0, 60.0),
                                       roll_deg=(-60.0, 60.0), tilt_deg=10.0), "", n, 0.1, status,
                   np.full(n, 50), rng.uniform(0.4, 0.9, n), rng.uniform(0, 60, n), roll, 0)
    seen = {}
    monkeypatch.setattr(bars.plt, "close", lambda fig: seen.setdefault("fig", fig))
    plot_success_map(m, tmp_path / "map.png")
    fig = seen["fig"]
    try:
        dist_ax, elev_ax, roll_ax, cell_ax = fig.axes[:4]
        marks = _no_success_markers(roll_ax)
        assert marks and all(x < -20 and y == 0 for x, y in marks)  # the failed roll bins
        assert not _no_success_markers(dist_ax)
        mesh = cell_ax.collections[0].get_array()
        assert np.ma.is_masked(mesh) and mesh.mask.any() and not mesh.mask.all()
        assert all("[%]" in ax.get_ylabel() for ax in (dist_ax, elev_ax, roll_ax))
        assert "wide" in fig._suptitle.get_text()
    finally:
        _close(fig)
