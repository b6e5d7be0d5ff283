"""`vsrl bench ros` in miniature: a few lockstep iterations of the sim + servo pair over
loopback DDS (the UDP-only profile) against the in-process loop (177 x 144, exact features). The figures are printed by
the bench, never asserted (no timing assertions); this checks that the pieces run and report."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("rclpy")


def test_bench_rows_for_one_size(capsys):
    from vsrl.bench import ros_loop

    # UDP only: it is the transport with sockets of its own to check; every other ROS test
    # runs on the default (shared-memory) profile.
    rows = ros_loop.measure(ros_loop.TASK, (177, 144), "exact", ["udp"], iterations=8, seed=0)
    assert [row.transport for row in rows] == ["udp"]
    for row in rows:
        assert row.size == (177, 144)
        assert row.iterations == row.ros_iterations == 8 - 1 - ros_loop.WARMUP
        for value in (row.inprocess_ms, row.ros_ms, row.inprocess_p90_ms, row.ros_p90_ms,
                      row.inprocess_cpu_ms, row.ros_cpu_ms):
            assert math.isfinite(value) and value >= 0
        assert row.notes == []  # the pair ended as vsrl.run did (max_iterations, 8 iterations)
        # the nodes' sockets were read while they ran; ros_loop raises if one left loopback
        assert row.sockets > 0
    text = ros_loop.format_rows(rows)
    assert "177 x 144" in text and "udp" in text and "CPU" in text


def test_the_udp_only_profile_is_chosen_by_name_and_stays_on_loopback():
    import xml.etree.ElementTree as ET

    from vsrl.ros import network

    env = network.subprocess_environment(7, base={"VSRL_ROS_TRANSPORT": "udp"})
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(network.UDP_PROFILE)
    assert network.is_loopback_configured(env)
    assert network.profile_for({}) == network.PROFILE  # shared memory unless asked
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(network.UDP_PROFILE).getroot()
    assert [t.text for t in root.iterfind(".//f:transport_descriptor/f:type", ns)] == ["UDPv4"]
    assert [a.text for a in root.iterfind(".//f:interfaceWhiteList/f:address", ns)] == ["127.0.0.1"]
    assert root.find(".//f:useBuiltinTransports", ns).text == "false"
    addresses = {a.text for a in root.iterfind(".//f:locator/f:udpv4/f:address", ns)}
    assert addresses == {"127.0.0.1"}
