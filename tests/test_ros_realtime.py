"""`vsrl ros sim --mode realtime`: a stale command halts the arm (MoveIt Servo's
incoming_command_timeout). While twists keep coming the joints move; once they stop, after the
timeout the sim applies zero twists, so the published joint velocities come to zero and stay
there, and the sim says so in one log line. No timing is asserted: the client waits (with a
generous deadline) for each state, never for a given time."""

from __future__ import annotations


import numpy as np
import pytest

pytest.importorskip("rclpy")

from test_ros_sim import running_sim, stop_sim


#: rad/s: "zero" joint velocity. MuJoCo's velocity servos bring qvel to ~1e-17 within two
#: control periods of zero commands (measured in-process); a moving joint here is ~0.17 rad/s.
REST = 1e-6


def test_a_stale_command_halts_the_joints():
    with running_sim("--mode", "realtime", "--set", "scene.control_dt=0.1",
                     "--command-timeout", "0.3") as (proc, client):
        client.spin_until(client.counts_reach(1))

        def joints_moving():
            client.send([0.0, 0.0, 0.05, 0.0, 0.0, 0.02], stamp=client.now())
            return np.abs(client.got["joints"][-1].velocity).max() > 1e-3

        client.spin_until(joints_moving)  # the held command drives the joints
        n_moving = len(client.got["joints"])

        def halted():  # no more commands: zero joint velocities in the last three states
            recent = client.got["joints"][-3:]
            return (len(client.got["joints"]) >= n_moving + 3
                    and all(np.abs(m.velocity).max() < REST for m in recent))

        client.spin_until(halted)
        still = len(client.got["joints"])
        client.spin_until(lambda: len(client.got["joints"]) >= still + 3)  # and it stays so
        after = [float(np.abs(m.velocity).max()) for m in client.got["joints"][still:]]
        assert all(v < REST for v in after), after
        out = stop_sim(proc)
        # one warning per halt (a loaded machine may delay a send past the timeout once more)
        assert out.count("halting the camera") >= 1, out
        assert "Traceback" not in out, out
