"""`vsrl bench ros` in miniature: a few lockstep iterations of the sim + servo pair over
loopback DDS against the in-process loop (177 x 144, exact features). The figures are printed by
the bench, never asserted (no timing assertions); this checks that the pieces run and report."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("rclpy")


def test_bench_rows_for_one_size(capsys):
    from vsrl.bench import ros_loop

    rows = ros_loop.measure(ros_loop.TASK, (177, 144), "exact", ["shm"], iterations=12, seed=0)
    assert len(rows) == 1
    row = rows[0]
    assert row.transport == "shm" and row.size == (177, 144)
    assert row.iterations == row.ros_iterations == 12 - 1 - ros_loop.WARMUP
    for value in (row.inprocess_ms, row.ros_ms, row.inprocess_p90_ms, row.ros_p90_ms):
        assert math.isfinite(value) and value > 0
    assert row.notes == []  # the pair ended as vsrl.run did (max_iterations, 12 iterations)
    assert row.sockets > 0  # the nodes' sockets were read while they ran (all on loopback)
    text = ros_loop.format_rows(rows)
    assert "177 x 144" in text and "shm" in text
