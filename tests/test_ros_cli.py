"""`vsrl ros` without ROS 2's Python client installed: a clear message and exit 2, no traceback."""

import sys

import pytest

from vsrl.ros import __main__ as ros_cli


@pytest.mark.parametrize("command", ["sim", "servo"])
def test_missing_rclpy_exits_2_with_the_install_hint(command, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rclpy", None)  # import rclpy now raises ModuleNotFoundError
    code = ros_cli.main([command, "tasks/6_1_1_ideal_qlearning.toml", "--out", "/nonexistent/never-written"]
                        if command == "servo" else [command, "tasks/6_1_1_ideal_qlearning.toml"])
    err = capsys.readouterr().err
    assert code == 2
    assert "pip install -e '.[ros]'" in err and "Traceback" not in err
