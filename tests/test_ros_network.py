"""The network rule for ROS: every socket of a vsrl ROS process is bound to loopback.

Two processes, each started through vsrl.ros.network (the loopback profile), pass one
640 x 480 rgb8 image over DDS; while both run, every UDP/TCP socket they hold must be bound to
127.0.0.1. The checker itself is checked on a plain Python UDP socket bound to 0.0.0.0 (no DDS
is ever started without the profile).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from loopback_sockets import sockets_of, unique_domain_id, violations

from vsrl.ros import network

ROOT = Path(__file__).resolve().parents[1]

#: a peer: publishes (or waits for) one image on topic "vsrl_test_image", prints READY when its
#: node exists and DONE when its part is over, then waits for stdin to close (so the test reads
#: its sockets while it is alive).
PEER = textwrap.dedent("""
    import sys, time
    from vsrl.ros import network
    network.init()
    import rclpy
    from sensor_msgs.msg import Image
    role = sys.argv[1]
    node = rclpy.create_node("vsrl_test_" + role)
    print("READY", flush=True)
    deadline = time.monotonic() + 30
    if role == "pub":
        pub = node.create_publisher(Image, "vsrl_test_image", 10)
        msg = Image(height=480, width=640, encoding="rgb8", step=640 * 3,
                    data=bytes(range(256)) * (640 * 480 * 3 // 256))
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        for _ in range(20):  # best-effort discovery can drop the first samples
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.05)
        print("DONE", flush=True)
    else:
        got = []
        node.create_subscription(Image, "vsrl_test_image", got.append, 10)
        while not got and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        m = got[0] if got else None
        print("DONE", (m.width, m.height, m.encoding, len(m.data), bytes(m.data[:4]).hex())
              if m else None, flush=True)
    sys.stdin.read()
    node.destroy_node()
    network.shutdown()
""")


def _start_peer(role: str, domain_id: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", PEER, role], cwd=ROOT, text=True,
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env=network.subprocess_environment(domain_id))


def _read_line(proc: subprocess.Popen, prefix: str) -> str:
    line = proc.stdout.readline()
    assert line.startswith(prefix), (line, proc.stderr.read() if proc.poll() is not None else "")
    return line


def test_image_round_trip_binds_only_loopback():
    ros_domain_id = unique_domain_id()
    sub = _start_peer("sub", ros_domain_id)
    pub = _start_peer("pub", ros_domain_id)
    try:
        for proc in (sub, pub):
            _read_line(proc, "READY")
        done_pub = _read_line(pub, "DONE")
        done_sub = _read_line(sub, "DONE")
        assert done_pub.strip() == "DONE"
        assert "(640, 480, 'rgb8', 921600, '00010203')" in done_sub, done_sub
        for proc in (sub, pub):  # both still alive, their participants up
            held = sockets_of(proc.pid)
            assert any(s.protocol.startswith("udp") for s in held), held
            assert violations(proc.pid) == [], violations(proc.pid)
    finally:
        for proc in (sub, pub):
            proc.stdin.close()
        for proc in (sub, pub):
            assert proc.wait(timeout=30) == 0, proc.stderr.read()


def test_checker_flags_a_socket_on_every_interface():
    """A plain UDP socket on 0.0.0.0 (no DDS) must be reported; one on 127.0.0.1 must not."""
    code = textwrap.dedent("""
        import socket, sys
        wild = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); wild.bind(("0.0.0.0", 0))
        local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); local.bind(("127.0.0.1", 0))
        print(wild.getsockname()[1], local.getsockname()[1], flush=True)
        sys.stdin.read()
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        wild_port, local_port = map(int, proc.stdout.readline().split())
        held = {(s.address, s.port) for s in sockets_of(proc.pid)}
        assert ("0.0.0.0", wild_port) in held and ("127.0.0.1", local_port) in held, held
        assert [(s.address, s.port) for s in violations(proc.pid)] == [("0.0.0.0", wild_port)]
    finally:
        proc.stdin.close()
        proc.wait(timeout=10)


def test_environment_points_at_the_committed_profile(monkeypatch):
    env = network.subprocess_environment(7, base={"ROS_DISCOVERY_SERVER": "10.0.0.1:11811",
                                                  "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]) == network.PROFILE
    assert network.PROFILE.is_file()
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert env["ROS_DOMAIN_ID"] == "7" and "ROS_DISCOVERY_SERVER" not in env
    assert network.is_loopback_configured(env)
    text = network.PROFILE.read_text()
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text
    assert "<address>127.0.0.1</address>" in text and "0.0.0.0" not in text


def test_every_rclpy_import_goes_through_network():
    """No vsrl module imports rclpy (or creates a DDS context) except vsrl/ros/network.py."""
    offenders = []
    for path in (ROOT / "vsrl").rglob("*.py"):
        if path.name == "network.py" and path.parent.name == "ros":
            continue
        for line in path.read_text().splitlines():
            stripped = line.strip()
            if stripped.startswith(("import rclpy", "from rclpy")) or "rclpy.init(" in stripped:
                # a module may import rclpy after network.import_rclpy()/init() ran; it must
                # say so by importing network first (checked below)
                offenders.append(path)
                break
    unguarded = [p for p in offenders if "from vsrl.ros import network" not in p.read_text()
                 and "from . import network" not in p.read_text()]
    assert unguarded == [], unguarded
    assert "rclpy.init(" not in "".join(p.read_text() for p in offenders)


def test_refuses_when_rclpy_was_initialised_without_the_profile(monkeypatch):
    """configure() raises if rclpy is live and the profile was not in force (no DDS started:
    a stand-in rclpy module reports ok())."""
    import types

    fake = types.ModuleType("rclpy")
    fake.ok = lambda: True
    monkeypatch.setitem(sys.modules, "rclpy", fake)
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    with pytest.raises(network.NetworkError, match="loopback profile"):
        network.configure()
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ
