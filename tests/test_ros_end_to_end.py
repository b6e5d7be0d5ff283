"""End to end over loopback: `vsrl ros sim` and `vsrl ros servo` in two processes reproduce
`vsrl.run` (lockstep, same seed): IBVS on 6.1.1 with exact and with rendered features, and the
hybrid (NN Q-learning, then IBVS) on 6.3 with exact features (a long run, marked slow).

Both processes get the loopback profile through vsrl.ros.network.subprocess_environment (their
own entry points load it again before rclpy starts); while the servo runs, every UDP/TCP socket
of both is read from /proc and must be bound to 127.0.0.1 / ::1.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from loopback_sockets import sockets_of, unique_domain_id, violations

from vsrl.ros import network

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "tasks" / "6_1_1_ideal_qlearning.toml"
#: IBVS at lambda = 0.05 converges from Table 1's start in ~120 iterations (0.008, the paper's,
#: takes thousands; 0.065 and above halt the arm at a singularity on the first step).
SETTINGS = ["--set", 'controller.kind="ibvs"', "--set", "ibvs.lam=0.05",
            "--set", 'run.rerun="off"', "--seed", "0"]
HYBRID_TASK = ROOT / "tasks" / "6_3_hybrid.toml"
#: 6.3's hybrid under its noise, depth and calibration errors, the NN trained online in the
#: servo process as in vsrl.run's: its first 300 iterations (step 1 ends near iteration 20,
#: then step 2 switches between IBVS and NN-RL). The whole run, converged in 917 iterations both
#: ways, is `vsrl bench ros --side-by-side` (docs/ros_side_by_side.png): about a minute more.
HYBRID_SETTINGS = ["--set", 'run.rerun="off"', "--set", "controller.max_iterations=300",
                   "--seed", "0"]


def _csv(path: Path) -> dict:
    rows = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    return {name: rows[name] for name in rows.dtype.names}


def _sample_sockets(procs, seen: dict, bad: list) -> None:
    for name, proc in procs.items():
        if proc.poll() is not None:
            continue
        try:
            held = sockets_of(proc.pid)
            bad.extend((name, s) for s in violations(proc.pid))
        except (FileNotFoundError, ProcessLookupError):  # ended between poll and read
            continue
        seen[name] |= {s.protocol for s in held}


@pytest.mark.parametrize("task, settings, source, timeout, status", [
    pytest.param(TASK, SETTINGS, "exact", 120, "converged", id="exact"),
    pytest.param(TASK, SETTINGS, "pixels", 120, "converged", id="pixels"),
    pytest.param(HYBRID_TASK, HYBRID_SETTINGS, "exact", 600, "max_iterations", id="hybrid-6_3",
                 marks=pytest.mark.slow)])
def test_ros_pair_reproduces_vsrl_run(tmp_path, task, settings, source, timeout, status):
    """exact: the projection at the pose the sim publishes; pixels: blobs in the rendered
    image that crossed DDS (6.1.1's true depth still reads the published pose)."""
    from vsrl import run as vsrl_run

    settings = [*settings, "--set", f'features.source="{source}"']

    ref_dir = tmp_path / "inproc"
    exit_code = 0 if status == "converged" else 3  # vsrl.run's codes, which the servo keeps
    assert vsrl_run.main([str(task), *settings, "--out", str(ref_dir), "--no-figures",
                          "--quiet"]) == exit_code
    ref = json.loads((ref_dir / "summary.json").read_text())

    env = network.subprocess_environment(unique_domain_id())
    ros_dir = tmp_path / "ros"
    sim = subprocess.Popen([sys.executable, "-m", "vsrl.ros", "sim", str(task), *settings],
                           cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    servo = subprocess.Popen([sys.executable, "-m", "vsrl.ros", "servo", str(task), *settings,
                              "--out", str(ros_dir), "--no-figures", "--first-image-timeout", "60"],
                             cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
    procs = {"sim": sim, "servo": servo}
    seen = {"sim": set(), "servo": set()}
    bad: list = []
    try:
        deadline = time.monotonic() + timeout
        while servo.poll() is None and time.monotonic() < deadline:
            _sample_sockets(procs, seen, bad)
            time.sleep(0.2)
        _sample_sockets(procs, seen, bad)  # the sim, still up after the servo ended
        servo_rc = servo.wait(timeout=30)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        sim_rc = sim.wait(timeout=30)
        servo.wait(timeout=30)
    servo_log, sim_log = servo.stdout.read(), sim.stdout.read()
    assert servo_rc == exit_code, servo_log
    assert sim_rc == 0, sim_log
    assert bad == [], bad
    assert "udp" in seen["sim"] and "udp" in seen["servo"], seen  # their DDS was up when read

    got = json.loads((ros_dir / "summary.json").read_text())
    assert got["status"] == ref["status"] == status
    assert abs(got["iterations"] - ref["iterations"]) <= 1
    assert got["transport"] == "ros2" and got["simulation_pose"] is True
    a, b = _csv(ref_dir / "trajectory.csv"), _csv(ros_dir / "trajectory.csv")
    n = min(len(a["iteration"]), len(b["iteration"]))
    # The same twists from the same images: the rows agree to the CSV's precision.
    for column in ("x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz", "u0", "v0", "u3", "v3",
                   "q0", "q5", "error_norm"):
        assert np.allclose(a[column][:n], b[column][:n], atol=1e-6, equal_nan=True), column
    assert (ros_dir / "config.toml").is_file()
