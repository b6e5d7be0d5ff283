"""The `python -m vsrl.run` command line: exit codes, outputs, config errors (issue 5 points 1-3)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vsrl import run as runner

REPO = Path(__file__).resolve().parents[1]
TASKS = sorted((REPO / "tasks").glob("*.toml"))


def write(tmp_path, text, name="task.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_every_task_config_loads():
    from vsrl.servo.config import load_text

    assert len(TASKS) >= 10
    for path in TASKS:
        cfg = load_text(path.read_text(), str(path))
        assert cfg.task.paper_section, path


def test_short_run_writes_every_output(tmp_path):
    out = tmp_path / "out"
    code = runner.main([str(REPO / "tasks/6_3_ibvs.toml"), "--out", str(out), "--rerun", "save",
                        "--max-iterations", "30", "--quiet", "--seed", "4",
                        "--set", "disturbances.noise_sigma_px=2.0"])
    assert code == runner.EXIT_NOT_CONVERGED  # 30 iterations are not enough
    summary = json.loads((out / "summary.json").read_text())
    for key in ("task", "controller", "seed", "status", "converged", "iterations",
                "final_error_norm_px", "error_norm_at_iterations", "rl_active_fraction",
                "iterations_with_lost_features", "min_visible_features", "camera_path_length_m",
                "final_position_error_m", "final_orientation_error_deg", "wall_time_s",
                "iterations_per_second"):
        assert key in summary, key
    assert summary["status"] == "max_iterations" and summary["iterations"] == 30
    assert summary["seed"] == 4
    assert (out / "recording.rrd").stat().st_size > 0
    assert len((out / "trajectory.csv").read_text().splitlines()) == 31
    assert len(list((out / "figures").glob("*.png"))) >= 5
    # The resolved config repeats the run.
    from vsrl.servo.config import load_text

    resolved = load_text((out / "config.toml").read_text(), "config.toml")
    assert resolved.disturbances.noise_sigma_px == 2.0 and resolved.run.seed == 4


BAD_CONFIGS = [
    ("[scene]\nwidht = 640\n", "scene.widht"),
    ("[ibvs]\nlam = nan\n", "ibvs.lam"),
    ("[controller]\ntolerance_px = 0.0\n", "controller.tolerance_px"),
    ("[scene]\nwidth = 'big'\n", "scene.width"),
    ("[disturbances]\ncalibration = [1.0, -0.9, 1.0, 1.0]\n", "disturbances.calibration"),
    ("[scene]\ncontrol_dt = -0.04\n", "scene.control_dt"),
    ("[depth]\nconstant_m = inf\n", "depth.constant_m"),
    ("[rl]\narea1_cells = [40, 3]\n", "rl.area1_cells"),
    ("[scene]\nwidth = 4000\nheight = 3000\n", "exceeds"),
]


def test_a_bad_config_exits_2_from_the_command_line_with_no_traceback(tmp_path):
    text, key = BAD_CONFIGS[0]
    path = write(tmp_path, text)
    proc = subprocess.run([sys.executable, "-m", "vsrl.run", str(path), "--out", str(tmp_path / "o"),
                           "--quiet"], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert key in proc.stderr and str(path) in proc.stderr
    assert "Traceback" not in proc.stderr


# The rest through vsrl.run's main in this process: a fresh interpreter per case cost ~3.5 s of
# imports each, for the same code path as the case above.
@pytest.mark.parametrize("text,key", BAD_CONFIGS)
def test_bad_configs_exit_2_with_the_key_and_no_traceback(tmp_path, capsys, text, key):
    path = write(tmp_path, text)
    assert runner.main([str(path), "--out", str(tmp_path / "o"), "--quiet"]) == runner.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert key in err and str(path) in err
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_missing_file_and_bad_override_exit_2(tmp_path, capsys):
    assert runner.main([str(tmp_path / "nope.toml")]) == runner.EXIT_BAD_INPUT
    assert runner.main([str(REPO / "tasks/6_3_ibvs.toml"), "--set", "ibvs.lam=-3",
                        "--out", str(tmp_path / "o")]) == runner.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "nope.toml" in err and "ibvs.lam" in err


def test_unwritable_output_folder_is_reported_before_the_run(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = runner.main([str(REPO / "tasks/6_3_ibvs.toml"), "--out", str(blocker / "sub")])
    assert code == runner.EXIT_BAD_INPUT
    assert "not writable" in capsys.readouterr().err


@pytest.mark.parametrize("text,key", [
    ("[scene]\nfovy_deg = 0.0\n", "scene.fovy_deg"),
    ("[scene]\nfovy_deg = -30.0\n", "scene.fovy_deg"),
    ("[ibvs]\nlam = 0.0\n", "ibvs.lam"),
    ("[scene]\nmodel_file = \"models/no_such_scene.xml\"\n", "scene.model_file"),
])
def test_more_bad_inputs_exit_2(tmp_path, capsys, text, key):
    path = write(tmp_path, text)
    code = runner.main([str(path), "--out", str(tmp_path / "o"), "--quiet"])
    assert code == runner.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert key in err and str(path) in err


def test_custom_model_file_and_field_of_view_are_used(tmp_path):
    code = runner.main([str(REPO / "tasks/6_3_ibvs.toml"), "--out", str(tmp_path / "o"), "--quiet",
                        "--rerun", "off", "--no-figures", "--max-iterations", "3",
                        "--set", 'scene.model_file="models/scene_arm_points.xml"',
                        "--set", "scene.fovy_deg=50.0"])
    assert code == runner.EXIT_NOT_CONVERGED
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["iterations"] == 3
