"""The controller bench end to end on 2 seeds (short episodes), and its start sets (drawn by
the environment from tasks/table*_near.toml)."""

import json

import numpy as np

from vsrl.experiments import controller_bench as bench


def test_start_sets_are_the_paper_starts_and_the_near_tasks_seeds():
    sets = bench.start_sets(20)
    assert list(sets) == ["table1", "table2", "table1_near", "table2_near"]
    for name, (pos, rpy) in bench.STARTS.items():
        [(seed, ov)] = sets[name]
        assert seed == 0 and 'start.distribution="none"' in ov
        near = sets[f"{name}_near"]
        assert [s for s, _ in near] == list(range(1, 21))
        assert 'start.distribution="box"' in near[0][1]
        assert all(o == near[0][1] for _, o in near)  # only the seed differs


def test_starts_json_comes_from_the_recorded_draws():
    sets = {"table1": [(0, [])], "table1_near": [(1, []), (2, [])]}
    rec = lambda s, i, xyz: {"labels": {"start_set": s, "start": i}, "start_xyz_o": xyz,
                             "start_rpy_deg_o": [1.0, 2.0, 3.0]}
    records = [rec("table1", 0, [0.1, 0.2, 0.3]), rec("table1_near", 1, [0.4, 0.5, 0.6]),
               rec("table1_near", 1, [0.4, 0.5, 0.6])]
    out = bench.drawn_starts(records, sets)
    assert out["sets"]["table1"] == [[[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]]]
    assert out["sets"]["table1_near"] == [[[0.4, 0.5, 0.6], [1.0, 2.0, 3.0]], None]
    assert out["seeds"]["table1_near"] == [1, 2] and out["same_start_per_seed"]
    records.append(rec("table1_near", 1, [0.4, 0.5, 0.7]))
    assert not bench.drawn_starts(records, sets)["same_start_per_seed"]


def test_bench_runs_end_to_end_on_two_seeds(tmp_path):
    out = tmp_path / "bench"
    args = ["--seeds", "2", "--max-iterations", "8", "--workers", "2", "--out", str(out), "--quiet",
            "--set", "rl.rehearsal_episodes=1"]
    assert bench.main(args) == 0
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    ctrls, skipped = bench.available_controllers({})
    # every runnable controller x (1 + 1 + 2 + 2 starts) x 2 disturbances, none crashed
    assert len(records) == len(ctrls) * 6 * 2
    assert all(r["status"] != "error" for r in records), [r.get("error") for r in records]
    table = (out / "controllers.md").read_text()
    for name in ctrls:
        assert f"| {name} | table2_near |" in table
    assert (out / "controllers.png").stat().st_size > 10_000
    # the environment drew the near starts (+-5 cm, +-5 deg of the paper's), the same one for
    # every controller and disturbance of a seed, and they are what starts.json lists
    starts = json.loads((out / "starts.json").read_text())
    assert starts["same_start_per_seed"] and starts["seeds"]["table2_near"] == [1, 2]
    for name, (pos, rpy) in bench.STARTS.items():
        assert starts["sets"][name] == [[list(pos), list(rpy)]]
        near = starts["sets"][f"{name}_near"]
        assert len(near) == 2 and near[0] != near[1]
        assert np.abs(np.array([p for p, _ in near]) - pos).max() <= 0.05 + 1e-6
        assert np.abs(np.array([r for _, r in near]) - rpy).max() <= 5.0 + 1e-6
    drawn = [r for r in records if r["labels"]["start_set"].endswith("_near")]
    assert all(r["start_distribution"] == "box" and r["start_attempts"] >= 1 for r in drawn)
    # resumable: a second run finds every episode done
    assert bench.main(args) == 0
    assert len((out / "results.jsonl").read_text().splitlines()) == len(records)


def test_the_bench_is_reachable_from_report_and_bench_and_checks_its_arguments(capsys):
    from vsrl import report
    from vsrl.bench.__main__ import main as bench_main

    for main in (report.main, bench_main):
        assert main(["controllers", "--seeds", "-1", "--quiet"]) == 2
        assert "--seeds must be >= 0" in capsys.readouterr().err
