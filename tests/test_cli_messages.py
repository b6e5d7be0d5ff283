"""What the command line says when the user gets something wrong (issue 26, item 5): every
message names what the user typed, with the closest known name where there is one; --quiet
still names the run folder; the end table shows only what the controller has; a failed run
leaves no folder that looks like a finished one. Complements tests/test_cli.py and
tests/test_failures_config.py (the message format file: key = value: why)."""

import json
from pathlib import Path

import pytest

from vsrl import run as runner
from vsrl.servo.config import ConfigError, check_keys, load_text

REPO = Path(__file__).resolve().parents[1]
HYBRID, IBVS = REPO / "tasks/6_3_hybrid.toml", REPO / "tasks/6_3_ibvs.toml"
FAST = ["--rerun", "off", "--no-figures", "--set", 'scene.plant="free"', "--set", 'features.source="exact"']
#: 0.25 m in front of the target: every point in view, the tracked one in the top-left
#: corner cell, so the hybrid's 9 x 7 area 1 centred there leaves the grid.
CLOSE = "desired.position=[0.8, -0.6, 0.25]"


def error_of(capsys, argv) -> str:
    """vsrl.run's one error line for ``argv`` (exit 2, no traceback)."""
    assert runner.main([str(a) for a in argv]) == runner.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "Traceback" not in err, err
    return err


def message(overrides, task=HYBRID) -> str:
    with pytest.raises(ConfigError) as err:
        load_text(task.read_text(), str(task), overrides)
    return str(err.value)


@pytest.mark.parametrize("override,expected", [
    ("scene.widht=100", "scene.widht = 100 (from --set): unknown key; did you mean scene.width?"),
    ("scene.tolerance_px=2", "did you mean controller.tolerance_px?"),  # the key of another section
    ("rl.netwrk.lr=0.1", "rl.netwrk (from --set): unknown table; did you mean rl.network?"),
    ('run.rerun="sav"', "run.rerun = 'sav' (from --set): Input should be 'off', 'save' or 'spawn'; "
                        "did you mean 'save'?"),
    ('controller.kind="ibvss"', "unknown controller kind; did you mean 'ibvs'? known: hybrid, ibvs"),
])
def test_a_mistyped_key_or_value_gets_the_closest_known_one(override, expected):
    assert expected in message([override])


def test_an_unknown_section_is_named_as_typed_not_printed_as_a_dict():
    text = message(["controler.kind=ibvs"])
    assert "controler (from --set): unknown section; did you mean controller?" in text
    assert "{" not in text
    assert "the sections are task, scene," in message(["nosuch.key=1"])


def test_a_mistake_in_the_task_file_names_the_file_and_no_override(tmp_path):
    path = tmp_path / "task.toml"
    path.write_text(IBVS.read_text() + "\n[run]\nimage_evry = 2\n")
    with pytest.raises(ConfigError) as err:
        load_text(path.read_text(), str(path))
    assert str(err.value) == f"{path}: run.image_evry = 2: unknown key; did you mean run.image_every?"


def test_a_cross_check_blames_the_key_the_user_set():
    # The image the user narrowed cannot hold area 1: scene.width is named, not rl.area1_cells.
    text = message(["scene.width=100"])
    assert ": scene.width = 100 (from --set): then rl.area1_cells = [9, 7] is larger than the " \
           "5 x 24 grid" in text
    # With the area itself set, the area is named (the existing form of the message).
    assert "rl.area2_cells = [33, 3] (from --set): is larger than the 32 x 24 grid" in \
        message(["rl.area2_cells=[33, 3]"])
    assert "controller.lost_target_iterations = 2 (from --set): then controller.stale_iterations = 3" \
        in message(["controller.lost_target_iterations=2"])


def test_an_option_is_named_as_the_option(capsys):
    err = error_of(capsys, [IBVS, "--max-iterations", "0"])
    assert "controller.max_iterations = 0 (from --max-iterations)" in err


def test_check_keys_finds_a_sweep_axis_key_no_task_has():
    check_keys(["scene.width", "start.box.position_m", "rl.network.lr"], "s.toml")
    with pytest.raises(ConfigError, match=r"s.toml: scene.widht: unknown key; did you mean scene.width\?"):
        check_keys(["scene.width", "scene.widht"], "s.toml")


@pytest.mark.parametrize("typed", ["tasks/6_3_hybird.toml", "6_3_hybird"])
def test_a_missing_task_file_gets_the_closest_task(capsys, monkeypatch, typed):
    monkeypatch.chdir(REPO)
    err = error_of(capsys, [typed])
    assert f"{typed}: task config not found; did you mean tasks/6_3_hybrid.toml?" in err


def test_the_rl_areas_are_checked_only_for_the_hybrid(tmp_path, capsys):
    """IBVS with a close desired pose needs no area overrides; the hybrid, which switches on
    the areas, is refused naming the --set that moved the goal, and leaves no folder."""
    out = tmp_path / "ibvs"
    code = runner.main([str(IBVS), "--out", str(out), "--max-iterations", "3", *FAST, "--set", CLOSE])
    table = capsys.readouterr().out
    assert code == runner.EXIT_NOT_CONVERGED and (out / "trajectory.csv").is_file()
    # The end table of a controller without steps: the status once, no step or RL lines.
    status = [line for line in table.splitlines() if line.startswith("status")]
    assert status and status[0].split() == ["status", "max_iterations"]
    assert "step 1" not in table and "RL active fraction" not in table
    assert table.strip().splitlines()[-1] == f"outputs: {out}"

    out = tmp_path / "made" / "hybrid"
    err = error_of(capsys, [HYBRID, "--out", out, *FAST, "--set", CLOSE])
    assert "desired.position = [0.8, -0.6, 0.25] (from --set): then rl.area1_cells = [9, 7] " \
           "leaves the 32 x 24 grid" in err
    assert not (tmp_path / "made").exists()  # what the failed run made is gone again


def test_quiet_prints_the_run_folder_alone(tmp_path, capsys):
    out = tmp_path / "out"
    runner.main([str(IBVS), "--out", str(out), "--max-iterations", "2", "--quiet", *FAST])
    printed = capsys.readouterr()
    assert printed.out == f"{out}\n" and printed.err == ""


def test_a_policy_run_shows_its_policy_not_an_rl_fraction(tmp_path, capsys):
    out = tmp_path / "out"
    runner.main([str(IBVS), "--out", str(out), "--max-iterations", "2", *FAST,
                 "--set", 'controller.kind="policy"', "--set", 'controller.policy="policies/ppo_table1.json"'])
    table = capsys.readouterr().out
    assert "ppo_table1.json (ppo)" in table and "RL active fraction" not in table and "step 1" not in table


def test_the_hybrids_table_keeps_its_steps():
    from vsrl.telemetry import format_summary_table

    summary = {"task": "t", "controller": "hybrid_q_learning", "status": "converged", "converged": True,
               "rl_active_fraction": 0.25, "step1_end_iteration": 40}
    table = format_summary_table(summary, two_step=True)
    assert "RL active fraction             0.250" in table and "step 1 ended at iteration      40" in table
    assert "converged: True" not in table


def test_a_run_that_fails_unexpectedly_says_where_its_partial_output_is(tmp_path, capsys, monkeypatch):
    import vsrl.servo.build

    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(vsrl.servo.build, "build_episode", broken)
    out = tmp_path / "out"
    assert runner.main([str(IBVS), "--out", str(out), "--quiet", *FAST]) == runner.EXIT_UNEXPECTED
    err = capsys.readouterr().err
    assert f"run failed (error); partial output in {out}" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error" and summary["error"] == "RuntimeError: a bug"
    assert (out / "config.toml").is_file()


def test_every_benchmark_is_in_bench_help(capsys):
    from vsrl.__main__ import main as vsrl_main
    from vsrl.bench import BENCHMARKS
    from vsrl.bench.__main__ import main as bench_main

    with pytest.raises(SystemExit):
        bench_main(["--help"])
    listed = capsys.readouterr().out
    assert len(BENCHMARKS) >= 11
    for name in BENCHMARKS:
        assert f"\n    {name} " in listed or f"\n    {name}\n" in listed, name
    assert bench_main(["contollers"]) == 2
    assert "unknown benchmark 'contollers'; did you mean 'controllers'?" in capsys.readouterr().err
    assert vsrl_main(["--help"]) == 0
    top = " ".join(capsys.readouterr().out.split())
    assert "benchmarks: " + ", ".join(BENCHMARKS) in top
    assert vsrl_main(["bnech"]) == 2
    assert "unknown command 'bnech'; did you mean 'bench'?" in capsys.readouterr().err


def test_sweep_report_and_train_name_what_was_mistyped(tmp_path, capsys, monkeypatch):
    from vsrl import report, sweep
    from vsrl.rl.gym_env import load_task

    monkeypatch.chdir(REPO)
    assert sweep.main(["tasks/sweeps/robustnes.toml"]) == 2
    assert "did you mean tasks/sweeps/robustness.toml?" in capsys.readouterr().err
    path = tmp_path / "s.toml"
    path.write_text(f'[sweep]\nname = "s"\ntask = "{IBVS}"\nmode = "grid"\n\n[grid]\n"scene.widht" = [1, 2]\n')
    assert sweep.main([str(path), "--out", str(tmp_path / "out")]) == 2
    assert "scene.widht: unknown key; did you mean scene.width?" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # nothing ran
    path.write_text(path.read_text().replace("scene.widht", "scene.width"))
    assert sweep.main([str(path), "--out", str(tmp_path / "out"), "--set", "ibvs.lamda=1"]) == 2
    assert "ibvs.lamda = 1 (from --set): unknown key; did you mean ibvs.lam?" in capsys.readouterr().err
    assert report.main(["controlers"]) == 2
    assert "did you mean 'controllers'?" in capsys.readouterr().err
    assert report.main(["controllers", "--only", "hybrid_qlearning"]) == 2
    assert "--only hybrid_qlearning: unknown controller; did you mean 'hybrid_q_learning'?" in \
        capsys.readouterr().err
    with pytest.raises(ConfigError, match=r"task config not found; did you mean tasks/6_3_ibvs.toml\?"):
        load_task("tasks/6_3_ibs.toml")
