"""The local Ray instance a sweep starts listens on loopback only (issue 25's network rule).

The instance is started by `vsrl.experiments.backends.run_ray`, the sweep backend itself, with
one point that fails at once (its task text is not TOML) so that one real Ray task runs on a
Ray worker. While Ray is up (inside `on_result`) every socket of the driver's Ray part and of
each process Ray started (GCS server, raylet, workers, agents) is listed with psutil.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import time

import pytest

ray = pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

from vsrl.experiments.backends import run_ray

# Ray processes that must each hold a listening socket before the check counts: without them
# the test would pass on a half-started instance.
ROLES = ("gcs_server", "raylet", "runtime_env_agent", "worker")
WAIT_S = 60.0


def _loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address.split("%")[0])
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped  # gRPC's dual-stack socket shows 127.0.0.1 as ::ffff:127.0.0.1
    return ip.is_loopback


def _role(proc: psutil.Process) -> str:
    cmd = proc.cmdline()
    head = cmd[0] if cmd else proc.name()
    if head.endswith("gcs_server"):
        return "gcs_server"
    if head.endswith("raylet"):
        return "raylet"
    if head.startswith("ray::RuntimeEnvAgent"):
        return "runtime_env_agent"
    if head.startswith("ray::DashboardAgent"):
        return "dashboard_agent"
    if head.startswith("ray::"):
        return "worker"  # ray::IDLE, ray::run_point
    return "other"  # the dashboard head, monitor, log monitor (no sockets of their own here)


def _inet(proc: psutil.Process) -> list:
    return [c for c in proc.net_connections(kind="inet")
            if c.type == socket.SOCK_DGRAM or c.status == psutil.CONN_LISTEN or c.raddr]


def _ray_sockets(driver_before: set) -> list[tuple[str, int, object]]:
    """(role, pid, connection) for the driver's new sockets and every child process's."""
    me = psutil.Process()
    rows = [("driver", me.pid, c) for c in _inet(me)
            if (c.type, c.laddr, c.raddr) not in driver_before]
    for child in me.children(recursive=True):
        try:
            role = _role(child)
            rows.extend((role, child.pid, c) for c in _inet(child))
        except psutil.Error:  # a worker that ended meanwhile
            continue
    return rows


def _listening_roles(rows) -> set[str]:
    return {role for role, _, c in rows
            if c.type == socket.SOCK_STREAM and c.status == psutil.CONN_LISTEN}


def test_the_local_ray_instance_binds_only_loopback():
    if ray.is_initialized():
        pytest.skip("another test left Ray running in this process")
    from ray._private import ray_constants

    env_before = os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")
    flag_before = ray_constants.ENABLE_RAY_CLUSTER
    me = psutil.Process()
    driver_before = {(c.type, c.laddr, c.raddr) for c in me.net_connections(kind="inet")}
    job = {"id": "loopback", "labels": {}, "task": "not_a_task.toml",
           "task_text": "this is [ not toml", "overrides": []}
    seen = {}

    def on_result(record: dict) -> None:
        seen["record"] = record
        deadline = time.monotonic() + WAIT_S
        rows = _ray_sockets(driver_before)
        while not set(ROLES) <= _listening_roles(rows) and time.monotonic() < deadline:
            time.sleep(0.25)
            rows = _ray_sockets(driver_before)
        seen["rows"] = rows

    run_ray([job], on_result, workers=1)

    assert seen["record"]["status"] == "error"  # the task ran on a Ray worker and came back
    rows = seen["rows"]
    described = [(role, pid, "udp" if c.type == socket.SOCK_DGRAM else f"tcp {c.status}",
                  c.laddr, c.raddr) for role, pid, c in rows]
    assert set(ROLES) <= _listening_roles(rows), described
    assert "driver" in _listening_roles(rows), described  # the driver's own gRPC server
    bad = [d for d, (_, _, c) in zip(described, rows)
           if not _loopback(c.laddr.ip) or (c.raddr and not _loopback(c.raddr.ip))]
    assert not bad, f"Ray sockets off loopback: {bad}"

    # Ray is down and the switch that made it local is back as it was.
    assert not ray.is_initialized()
    assert os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER") == env_before
    assert ray_constants.ENABLE_RAY_CLUSTER == flag_before
