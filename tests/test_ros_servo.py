"""The servo node's loop without ROS: `RemoteServo` fed a ServoEnv's observations reproduces
`vsrl.servo.episode.run_episode` row for row; tasks that need the simulator's pose are refused
for a real camera. Nothing here starts rclpy or opens a socket (the nodes' test is
tests/test_ros_end_to_end.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vsrl.ros.servo_node import EXIT_BAD_INPUT, RemoteServo, main, needs_pose
from vsrl.servo import task_run
from vsrl.servo.build import build_episode
from vsrl.servo.config import load_text

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "tasks" / "6_1_1_ideal_qlearning.toml"


def _cfg(*overrides):
    return load_text(TASK.read_text(), str(TASK), ['controller.kind="ibvs"', "run.seed=3",
                                                   'run.rerun="off"', *overrides])


@pytest.mark.parametrize("source, budget", [("exact", 25), ("pixels", 6)])
def test_remote_servo_reproduces_the_in_process_loop(source, budget):
    cfg = _cfg(f'features.source="{source}"', "ibvs.lam=0.05",
               f"controller.max_iterations={budget}", 'depth.mode="pnp"')
    ref = task_run.servo(build_episode(cfg, str(TASK)))
    sim = build_episode(cfg, str(TASK)).env  # stands in for the robot: images, poses, joints
    sim.task.render_images = True
    ep = build_episode(cfg, str(TASK))
    servo = RemoteServo(ep, cfg.run.seed)
    # pixels with PnP depth need no pose: the servo gets none (a real camera's case)
    pose = source == "exact"
    s = sim.reset(seed=cfg.run.seed)
    for _ in range(budget + 5):
        twist = servo.on_observation(s.image, s.camera_pose if pose else None,
                                     s.joint_positions, s.joint_velocities)
        if servo.status is not None:
            break
        s = sim.step(twist)
    assert servo.status == ref.result.status == "max_iterations"
    a, b = ref.result.trajectory.arrays(), servo.traj.arrays()
    assert len(servo.traj) == ref.result.iterations == budget
    for key in ("uv", "twist", "error_norm", "q"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    if not pose:
        assert np.all(np.isnan(b["camera_xyz_o"]))
    for env in (sim, ep.env):
        env.close()


def test_sim_only_settings_are_named_and_refused_for_a_real_camera(tmp_path, capsys):
    assert needs_pose(_cfg('features.source="exact"', 'depth.mode="pnp"'))
    assert needs_pose(_cfg('features.source="pixels"', 'depth.mode="true"'))
    assert not needs_pose(_cfg('features.source="pixels"', 'depth.mode="pnp"'))
    rc = main([str(TASK), "--no-sim-pose", "--out", str(tmp_path)])  # 6.1.1: depth "true"
    assert rc == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "depth.mode = 'true'" in err and "real camera" in err


def test_bad_override_is_bad_input(tmp_path, capsys):
    assert main([str(TASK), "--set", "ibvs.lam=-1", "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    assert "ibvs.lam" in capsys.readouterr().err
