"""Benchmarks: the timing proxies, the numpy reference network, and short smoke runs of
`python -m vsrl.bench loop|learning`. No assertion on timings (the machine is shared)."""

import math
import os

import numpy as np
import pytest
import torch

from vsrl.bench.common import fill_database
from vsrl.bench.numpy_qnet import NumpyQNet
from vsrl.bench.timing import StageTimer
from vsrl.control import QNetConfig, QNetwork, SampleDatabase


class _Thing:
    def work(self, x):
        return 2 * x


def test_stage_timer_keeps_columns_aligned():
    t, thing = StageTimer(), _Thing()
    t.wrap(thing, "work", "work")
    t.start()
    t.end_iteration()  # iteration 1: stage not called
    assert thing.work(3) == 6  # proxies return the wrapped result
    thing.work(1)
    t.end_iteration()  # iteration 2: called twice
    full, work = t.samples["full iteration"], t.samples["work"]
    assert len(full) == len(work) == 2
    assert work[0] == 0.0 and work[1] > 0.0
    assert thing.work.__wrapped__.__self__ is thing


def test_numpy_reference_matches_torch_sgd():
    net = QNetwork((32, 24), 4, QNetConfig(optimizer="sgd", lr=0.05, epochs=3),
                   torch.Generator().manual_seed(1))
    ref = NumpyQNet.from_torch(net.model, lr=0.05)
    rng = np.random.default_rng(0)
    x = rng.random((50, 3))
    y = rng.normal(0, 30, 50)
    assert np.allclose(ref.forward(x) * net.config.q_scale, net.q(x[:, :2] * [31, 23], x[:, 2] * 3))
    net.fit(x, y)
    ref.fit(x, y / net.config.q_scale, 3)
    after = NumpyQNet.from_torch(net.model, lr=0.05)
    for name in ("W1", "b1", "W2", "b2"):
        assert np.allclose(getattr(after, name), getattr(ref, name), atol=1e-12), name


def test_fill_database_reaches_capacity():
    db = SampleDatabase(capacity=550)
    assert fill_database(db, np.random.default_rng(0)) == 550


def test_loop_benchmark_smoke(tmp_path):
    from vsrl.bench.common import DEFAULT_TASK
    from vsrl.bench.loop import run_loop_benchmark

    r = run_loop_benchmark(DEFAULT_TASK, ["rl.rehearsal_episodes=0"], iterations=6, rerun="save",
                           bare_repeats=4, out_dir=tmp_path)
    assert (tmp_path / "bench.rrd").stat().st_size > 0  # logging went to a file
    for stage in ("render", "physics", "twist mapping", "features", "controller", "training",
                  "logging", "full iteration"):
        assert math.isfinite(r.stages_ms[stage]) and r.stages_ms[stage] >= 0, stage
    assert r.database_size == 550
    assert r.ratio > 0 and "ratio full iteration" in r.format()
    # The plant's own step (mapping + MuJoCo + re-maps) at the start pose, with and without
    # a render: the arm maps the twist there without halting, and the pair includes the step.
    assert r.plant_ok_fraction == 1.0
    assert 0 < r.plant_step_ms < r.plant_pair_ms and r.plant_ratio > 0
    assert "plant step with a typical twist" in r.format()
    assert 0 < r.cores_used <= (os.cpu_count() or 1) + 0.05  # CPU time / wall time


def test_typical_twist_is_the_median_moving_one():
    from vsrl.bench.loop import typical_twist

    twists = np.zeros((5, 6))
    twists[1, 0], twists[3, 0], twists[4, 0] = 3.0, 1.0, 2.0
    np.testing.assert_array_equal(typical_twist(twists), twists[4])
    assert typical_twist(np.zeros((3, 6))) is None


def test_learning_cli_smoke(capsys):
    from vsrl.bench.__main__ import main

    assert main(["learning", "--repeats", "3", "--iteration-ms", "10"]) == 0
    out = capsys.readouterr().out
    assert "share of the full iteration" in out and "torch / numpy" in out


def test_render_benchmark_parts_cover_what_they_say():
    """`vsrl.bench render --parts`: the scene built up part by part at the Table 2 start. With
    nothing drawn every pixel is the clear colour; the floor fills every pixel the target
    leaves (so "target + floor" is the cheapest full-image cover); the arm is out of this
    view; the full scene leaves no pixel empty."""
    from vsrl.bench.render import PARTS, format_parts, run_render_parts

    rows = run_render_parts("scene_arm_points.xml", starts=("table2",), size="177x144",
                            rounds=1, frames=2)
    by = {r.part: r for r in rows}
    assert list(by) == list(PARTS)
    assert all(r.ms > 0 and r.samples == 1 for r in rows)
    assert by["nothing drawn"].background_pixels == 177 * 144
    assert 0 < by["target"].background_pixels < 177 * 144
    assert by["target + floor"].background_pixels == 0
    assert by["full"].background_pixels == 0
    assert by["target + arm"].background_pixels == by["target"].background_pixels
    assert "target + floor" in format_parts(rows)


def test_render_benchmark_compares_full_and_target_only_scenes():
    from vsrl.bench.render import format_table, run_render_benchmark

    rows = run_render_benchmark(starts=("table1",), sizes=("177x144",), rounds=1, frames=2,
                                scenes=["scene_free_points.xml"])
    assert len(rows) == 1 and rows[0].samples == 1
    assert rows[0].full_ms > 0 and rows[0].target_ms > 0 and rows[0].backdrop_ms > 0
    assert "scene_free_points.xml" in format_table(rows)


def test_ros_bench_sets_each_ros_run_against_the_in_process_runs_around_it(tmp_path, monkeypatch):
    """`vsrl bench ros --repeats 2` alternates in-process, ROS, in-process, ROS, in-process;
    hand-worked: in-process medians 10, 12, 8 ms and ROS medians 14, 13 ms give added 3 and 3."""
    import json
    from types import SimpleNamespace

    from vsrl.bench import ros_loop

    n = ros_loop.WARMUP + 20
    in_ms, ros_ms = iter([10.0, 12.0, 8.0]), iter([14.0, 13.0])
    in_cpu, ros_cpu = iter([1.0, 3.0, 5.0]), iter([6.0, 7.0])  # ms per iteration
    result = SimpleNamespace(status="max_iterations", iterations=n)

    def fake_inprocess(task, overrides, seed, iterations):
        return (np.full(n, next(in_ms) / 1e3), np.arange(n + 1) * next(in_cpu) / 1e3, result)

    def fake_ros(task, overrides, seed, iterations, transport):
        out = tmp_path / f"ros{len(list(tmp_path.iterdir()))}"
        out.mkdir()
        (out / "summary.json").write_text(json.dumps({"status": "max_iterations", "iterations": n}))
        return np.full(n, next(ros_ms) / 1e3), np.arange(n + 1) * next(ros_cpu) / 1e3, 4, out

    monkeypatch.setattr(ros_loop, "inprocess_loop", fake_inprocess)
    monkeypatch.setattr(ros_loop, "ros_loop", fake_ros)
    (row,) = ros_loop.measure(ros_loop.TASK, (640, 480), "pixels", ["shm"], n, 0, repeats=2)
    assert row.added_runs_ms == pytest.approx([14 - 11, 13 - 10])
    assert row.added_ms == pytest.approx(3.0)
    assert row.added_cpu_runs_ms == pytest.approx([6 - 2, 7 - 4])
    assert row.inprocess_ms == pytest.approx(10.0) and row.ros_ms == pytest.approx(13.5)
    assert row.notes == [] and row.sockets == 4
    assert "3.00-3.00" in ros_loop.format_rows([row])
    with pytest.raises(ValueError, match="repeats"):
        ros_loop.measure(ros_loop.TASK, (640, 480), "pixels", ["shm"], n, 0, repeats=0)


def test_ros_bench_refuses_a_bad_setting_before_running_anything(capsys):
    from vsrl.bench import ros_loop

    assert ros_loop.main(["--set", "depth.mod=1", "--sizes", "177x144"]) == 2
    assert "did you mean depth.mode?" in capsys.readouterr().err
    assert ros_loop.main(["--repeats", "0"]) == 2
