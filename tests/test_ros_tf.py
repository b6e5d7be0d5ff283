"""tf2_msgs/TFMessage built by `python -m vsrl.ros build-interfaces`, and /tf from `vsrl ros sim`.

The package index has no tf2_msgs wheel; `make install-dev` builds it from
vsrl/ros/interfaces/tf2_msgs. With rclpy installed and tf2_msgs not, these tests fail (the sim
would publish no /tf). The message round-trips through rclpy's serialisation with the type hash
of ROS 2 Jazzy's tf2_msgs; the sim's /tf carries its one transform, world -> optical frame, equal
to /vsrl/camera_pose of the same stamp. The command's error paths run without building.
"""

from __future__ import annotations

import json
import fnmatch
import time
import tomllib
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from test_ros_sim import ROOT, running_sim, stop_sim

from vsrl.ros import build_interfaces, topics


def tf_message():
    """The TFMessage class; a failure (not a skip) when it does not import next to rclpy."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError as error:
        pytest.fail(f"tf2_msgs does not import ({error}): run python -m vsrl.ros build-interfaces",
                    pytrace=False)
    return TFMessage


def test_tf_message_round_trips_with_the_ros_type_hash():
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import deserialize_message, serialize_message

    TFMessage = tf_message()
    transforms = []
    for k in range(2):
        t = TransformStamped()
        t.header.stamp.sec, t.header.stamp.nanosec = 12 + k, 500_000_000
        t.header.frame_id, t.child_frame_id = "world", f"frame_{k}"
        t.transform.translation.x, t.transform.translation.z = 0.25 * k, -1.5
        t.transform.rotation.w, t.transform.rotation.y = 0.6, 0.8
        transforms.append(t)
    message = TFMessage(transforms=transforms)
    data = serialize_message(message)
    assert deserialize_message(data, TFMessage) == message
    assert deserialize_message(serialize_message(TFMessage()), TFMessage).transforms == []
    # the type description installed with the package: <prefix>/share/tf2_msgs/msg/
    import tf2_msgs

    prefix = Path(tf2_msgs.__file__).resolve().parents[4]
    description = json.loads((prefix / "share" / "tf2_msgs" / "msg" / "TFMessage.json").read_text())
    hashes = {h["type_name"]: h["hash_string"] for h in description["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == build_interfaces.TYPE_HASH


def test_sim_publishes_the_camera_pose_on_tf():
    """/tf's one transform is world -> wrist_camera_optical_frame and equals /vsrl/camera_pose
    for the same stamp. /tf is volatile, so the client steps the sim until a /tf sample comes."""
    TFMessage = tf_message()
    from vsrl.ros import messages

    # 6.3's IBVS task, exact features (test_ros_sim.OVERRIDES)
    with running_sim() as (proc, client):
        got_tf = []
        tf_sub = client.node.create_subscription(TFMessage, topics.TF, got_tf.append, 10)
        client.spin_until(client.counts_reach(1))
        client.spin_until(lambda: client.linked()() and tf_sub.get_publisher_count() >= 1)
        for _ in range(10):  # the sim's writer may learn of this reader an iteration later
            n = len(client.got["pose"])
            client.send([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])
            client.spin_until(lambda: len(client.got["pose"]) > n)
            deadline = time.monotonic() + 2.0  # /tf is another topic: it may come just after
            while not got_tf and time.monotonic() < deadline:
                client.executor.spin_once(timeout_sec=0.05)
            if got_tf:
                break
        assert got_tf, "no /tf message in 10 iterations"
        poses = {messages.seconds(p.header.stamp): p for p in client.got["pose"]}
        for message in got_tf:
            assert len(message.transforms) == 1
            (transform,) = message.transforms
            assert transform.header.frame_id == "world"
            assert transform.child_frame_id == "wrist_camera_optical_frame"
            assert transform == poses[messages.seconds(transform.header.stamp)]
        # the sim's /tf writer announces the type hash of ROS's tf2_msgs
        (info,) = client.node.get_publishers_info_by_topic(topics.TF)
        assert info.topic_type == "tf2_msgs/msg/TFMessage"
        assert str(info.topic_type_hash) == build_interfaces.TYPE_HASH
        stop_sim(proc)


def test_nothing_to_do_when_tf2_msgs_imports(monkeypatch, capsys):
    tf_message()

    def no_build(*args, **kwargs):
        raise AssertionError("nothing may be built")

    monkeypatch.setattr(build_interfaces, "build", no_build)
    assert build_interfaces.main([]) == 0
    assert "already installed" in capsys.readouterr().out


def test_missing_cmake_exits_2_naming_it(monkeypatch, capsys):
    real_which = build_interfaces.shutil.which
    monkeypatch.setattr(build_interfaces.shutil, "which",
                        lambda name, *a, **k: None if name == "cmake" else real_which(name, *a, **k))
    monkeypatch.setattr(build_interfaces.subprocess, "run", None)  # nothing may run
    assert build_interfaces.main(["--force"]) == 2
    err = capsys.readouterr().err
    assert "cmake not found" in err and "Traceback" not in err


def test_missing_compiler_and_build_package_exit_2_naming_them(monkeypatch, capsys):
    monkeypatch.setattr(build_interfaces.subprocess, "run", None)
    monkeypatch.setenv("CXX", "/nonexistent/c++")
    assert build_interfaces.main(["--force"]) == 2
    assert "no C++ compiler found" in capsys.readouterr().err
    monkeypatch.delenv("CXX")
    monkeypatch.setattr(build_interfaces, "BUILD_PACKAGES",
                        build_interfaces.BUILD_PACKAGES + ("ros-jazzy-no-such-package",))
    monkeypatch.setattr(build_interfaces, "find_tools", lambda: {})
    assert build_interfaces.main(["--force"]) == 2
    err = capsys.readouterr().err
    assert "ros-jazzy-no-such-package" in err and "pip install -e '.[ros]'" in err
    assert "ros-jazzy-ament-cmake," not in err  # only the missing ones are named


def test_failed_configure_prints_the_log_tail_and_keeps_the_log(monkeypatch, tmp_path, capsys):
    """A package whose CMakeLists fails at once: exit 1, the error in the printed tail, the log
    kept where the message says."""
    try:
        build_interfaces.find_tools()
    except build_interfaces.Missing as missing:
        pytest.skip(str(missing))
    (tmp_path / "CMakeLists.txt").write_text(
        'cmake_minimum_required(VERSION 3.16)\nmessage(FATAL_ERROR "vsrl test: stop here")\n')
    monkeypatch.setattr(build_interfaces, "PACKAGE", tmp_path)
    monkeypatch.setattr(build_interfaces, "check_build_packages", lambda: None)
    assert build_interfaces.main(["--force", "--prefix", str(tmp_path / "prefix")]) == 1
    captured = capsys.readouterr()
    assert "[1/4] configure" in captured.out and "[2/4]" not in captured.out
    assert "vsrl test: stop here" in captured.err and "Traceback" not in captured.err
    log = Path(captured.err.rsplit("full log: ", 1)[1].strip())
    assert "vsrl test: stop here" in log.read_text()
    import shutil

    shutil.rmtree(log.parent)
    assert not (tmp_path / "prefix").exists()


def test_build_packages_are_pinned_in_the_ros_extra():
    """BUILD_PACKAGES (what the command checks for) are the extra's pins, and the ament package
    is package data."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    pins = dict(r.split("==") for r in project["project"]["optional-dependencies"]["ros"])
    assert set(build_interfaces.BUILD_PACKAGES) <= set(pins)
    data = project["tool"]["setuptools"]["package-data"]["vsrl.ros"]
    package = build_interfaces.PACKAGE
    for path in ("package.xml", "CMakeLists.txt", "msg/TFMessage.msg"):
        assert (package / path).is_file()
        folder, name = str(Path("interfaces/tf2_msgs", path).parent), Path(path).name
        assert any(str(Path(p).parent) == folder and fnmatch.fnmatch(name, Path(p).name)
                   for p in data), path
    assert (package / "msg" / "TFMessage.msg").read_text().strip() == \
        "geometry_msgs/TransformStamped[] transforms"
