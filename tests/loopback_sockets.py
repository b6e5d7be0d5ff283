"""The tests' view of the network rule (docs/ros.md): the socket reader of
``vsrl.util.sockets`` (a vsrl ROS or Ray process may bind only 127.0.0.0/8 or ::1), and a ROS
domain id per test."""

from __future__ import annotations

import os

from vsrl.util.sockets import BoundSocket, sockets_of, violations  # noqa: F401 - the tests' API

_next_domain = [0]


def unique_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..101 for one test, different for each call in a process and unlikely
    to collide with a concurrent test process (DDS peers only talk within one domain id)."""
    _next_domain[0] += 1
    return (os.getpid() * 37 + _next_domain[0] * 11) % 101 + 1
