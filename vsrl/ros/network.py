"""The one way vsrl imports and initialises rclpy: loopback-only DDS unless asked otherwise.

ROS 2's default middleware (Fast DDS) discovers peers by multicast on every network interface and
binds its sockets to 0.0.0.0. vsrl's machines may send nothing beyond loopback, so every vsrl ROS
process loads the committed profile `fastdds_loopback.xml` (one UDPv4 transport whitelisted to
127.0.0.1, no built-in transports, unicast discovery to 127.0.0.1) *before* rclpy creates its
first DDS participant. Fast DDS reads the profile from ``FASTRTPS_DEFAULT_PROFILES_FILE`` once per
process, when the participant factory first loads, so the variable must be in ``os.environ``
before ``rclpy.init``; setting it afterwards does nothing. ``RMW_IMPLEMENTATION`` is pinned to
``rmw_fastrtps_cpp`` because the profile is Fast DDS's format and would be ignored by any other
middleware.

``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set to ``SYSTEM_DEFAULT`` (leave DDS to the profile), not to
``LOCALHOST``: measured here, LOCALHOST on its own leaves sockets on 0.0.0.0 and one on the
external address, and on top of the profile it brings two of them back.

    from vsrl.ros import network
    rclpy = network.import_rclpy()          # sets the environment, then imports rclpy
    context = network.init(domain_id=42)    # rclpy.init with the loopback profile in force

``network=True`` is for a user on a real robot network: the environment is left as the user set
it (DDS defaults or the user's own profile), with a warning that traffic leaves the machine.

Nothing in vsrl imports rclpy except through this module (tests/test_ros_network.py checks).
Importing this module does not import rclpy.
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
from pathlib import Path

log = logging.getLogger(__name__)

#: the committed loopback-only Fast DDS profile (package data, ships in the wheel).
PROFILE = Path(__file__).resolve().with_name("fastdds_loopback.xml")

#: the same without shared memory (UDPv4 on 127.0.0.1 only), chosen by VSRL_ROS_TRANSPORT=udp:
#: for comparison (vsrl bench ros) and hosts where /dev/shm is unusable.
UDP_PROFILE = PROFILE.with_name("fastdds_loopback_udp.xml")
TRANSPORT_VARIABLE = "VSRL_ROS_TRANSPORT"


def profile_for(environ=None) -> Path:
    """The loopback profile ``environ`` (default ``os.environ``) asks for: PROFILE (shared
    memory + UDPv4 on 127.0.0.1), or UDP_PROFILE when VSRL_ROS_TRANSPORT=udp."""
    environ = os.environ if environ is None else environ
    return UDP_PROFILE if environ.get(TRANSPORT_VARIABLE) == "udp" else PROFILE


#: the middleware the profile is written for.
RMW = "rmw_fastrtps_cpp"

#: variables that would make rmw or Fast DDS change the transports the profile sets: a
#: discovery server, static peers, the deprecated localhost-only switch.
_OVERRIDING = ("ROS_DISCOVERY_SERVER", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY",
               "FASTDDS_DEFAULT_PROFILES_FILE")


class NetworkError(RuntimeError):
    """rclpy was initialised (a DDS participant may exist) without vsrl's loopback profile."""


def loopback_environment(domain_id: int | None = None, environ=None) -> dict[str, str]:
    """The variables a loopback-only vsrl ROS process needs, e.g. for a subprocess's ``env``.

    ``domain_id`` (0..101; DDS ports grow with it) keeps concurrent test runs apart: two
    processes only talk if their domain ids agree. None leaves ``ROS_DOMAIN_ID`` as it is.
    ``environ`` (default ``os.environ``) chooses the profile (:func:`profile_for`).
    """
    env = {
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile_for(environ)),
        "RMW_IMPLEMENTATION": RMW,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
    }
    if domain_id is not None:
        if not 0 <= int(domain_id) <= 101:
            raise ValueError(f"domain_id must be in 0..101, got {domain_id!r}")
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    return env


def subprocess_environment(domain_id: int | None = None, base: dict | None = None) -> dict:
    """A copy of ``base`` (default ``os.environ``) with the loopback variables set and the
    overriding ones removed: pass it as ``env=`` to a child that starts a ROS node."""
    env = dict(os.environ if base is None else base)
    for name in _OVERRIDING:
        env.pop(name, None)
    env.update(loopback_environment(domain_id, environ=env))
    return env


def is_loopback_configured(environ=None) -> bool:
    """True when ``environ`` (default ``os.environ``) loads vsrl's profile with Fast DDS."""
    environ = os.environ if environ is None else environ
    profile = environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")
    return (profile is not None and Path(profile).resolve() == profile_for(environ)
            and environ.get("RMW_IMPLEMENTATION") == RMW
            and not any(environ.get(name) for name in _OVERRIDING))


def _rclpy_initialised() -> bool:
    """Whether rclpy's default context is live in this process (rclpy not imported = no)."""
    rclpy = sys.modules.get("rclpy")
    if rclpy is None:
        return False
    try:
        return bool(rclpy.ok())
    except Exception:  # noqa: BLE001 - a half-imported rclpy: treat as not initialised
        return False


def configure(network: bool = False, domain_id: int | None = None) -> None:
    """Put the loopback profile in force for this process (before rclpy initialises).

    network: False (default) = loopback only, the profile; True = leave DDS to the user's
    environment (real robot network; traffic leaves the machine).
    Raises NetworkError if rclpy is already initialised and the profile was not in force then:
    its participant may already be bound to every interface, and nothing can rebind it.
    """
    if network:
        warnings.warn("vsrl.ros: network=True, DDS uses the environment's settings (by default "
                      "multicast discovery on every interface): traffic leaves this machine",
                      stacklevel=2)
        log.warning("ROS networking left to DDS defaults / the user's profile (--network)")
        if domain_id is not None:
            os.environ["ROS_DOMAIN_ID"] = str(int(domain_id))
        return
    if _rclpy_initialised() and not is_loopback_configured():
        raise NetworkError(
            "rclpy was initialised before vsrl.ros.network set the loopback profile "
            f"(FASTRTPS_DEFAULT_PROFILES_FILE={os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')!r},"
            f" RMW_IMPLEMENTATION={os.environ.get('RMW_IMPLEMENTATION')!r}): its DDS participant "
            "may listen on every interface. Import rclpy only through vsrl.ros.network.")
    previous = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")
    if previous and Path(previous).resolve() != profile_for():
        log.warning("replacing FASTRTPS_DEFAULT_PROFILES_FILE=%s with vsrl's loopback profile "
                    "(use --network to keep your own)", previous)
    for name in _OVERRIDING:
        if os.environ.pop(name, None):
            log.warning("unset %s: it would override the loopback profile", name)
    os.environ.update(loopback_environment(domain_id))


def import_rclpy(network: bool = False, domain_id: int | None = None):
    """``configure(network, domain_id)``, then import and return the ``rclpy`` module."""
    configure(network=network, domain_id=domain_id)
    import rclpy  # the import this module exists to guard: only after configure()

    return rclpy


def init(args=None, network: bool = False, domain_id: int | None = None, **init_kwargs):
    """``rclpy.init(args=args, **init_kwargs)`` with the loopback profile in force (e.g.
    ``signal_handler_options`` to keep the caller's SIGINT/SIGTERM handlers); returns rclpy's
    default context. Idempotent: a process already initialised this way gets the context back.
    """
    rclpy = import_rclpy(network=network, domain_id=domain_id)
    if not rclpy.ok():
        rclpy.init(args=args, **init_kwargs)
    from rclpy.utilities import get_default_context

    return get_default_context()


def new_context(domain_id: int | None = None, network: bool = False, args=None):
    """A fresh, initialised rclpy Context of its own (not the default one) on ``domain_id``,
    with the loopback profile in force: for a process that talks to several domains (a test
    client per sim), or that must not share rclpy's global state. Create nodes with
    ``context=`` it and spin them with an executor of it; end it with ``context.try_shutdown()``.
    """
    rclpy = import_rclpy(network=network)
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(args=args, context=context, domain_id=domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    return context


def start_process(node_name: str, ros_args: list, network: bool = False,
                  domain_id: int | None = None):
    """A vsrl ROS command's start: SIGINT and SIGTERM only recorded (the command's loop ends on
    them, then it stops its node and rclpy itself), then rclpy initialised with the loopback
    profile in force (:func:`init`) and without rclpy's own signal handlers. Returns (rclpy,
    the list the signals are appended to)."""
    import signal

    stop: list = []

    def on_signal(signum, frame):
        stop.append(signum)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    rclpy = import_rclpy(network=network, domain_id=domain_id)
    # rclpy's modules only once configure() has put the loopback profile in force
    from rclpy.signals import SignalHandlerOptions

    init(args=[node_name, *ros_args], network=network, domain_id=domain_id,
         signal_handler_options=SignalHandlerOptions.NO)
    return rclpy, stop


def executor(context=None):
    """The executor the vsrl nodes spin on: rclpy's EventsExecutor (its callbacks dispatched from
    C++ as events arrive) where this rclpy has it and stderr is a real file, else the
    SingleThreadedExecutor. Per lockstep iteration the Python executor's wait-set rebuild and
    polling cost milliseconds of CPU on these machines (docs/bench/ros.md); both spin with
    ``spin_once(timeout_sec=...)``.
    Call only after :func:`init` or :func:`new_context`."""
    import io

    from rclpy.executors import SingleThreadedExecutor

    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # an older rclpy
        return SingleThreadedExecutor(context=context)
    try:
        return EventsExecutor(context=context)
    except io.UnsupportedOperation:
        # It enables faulthandler on sys.stderr, which needs a real file: not so where
        # stderr is captured in memory (pytest's capture, an embedding program).
        return SingleThreadedExecutor(context=context)


def add_options(parser) -> None:
    """The options every vsrl ROS command takes: --domain-id, --network (DDS defaults, for a
    real robot network, instead of the loopback profile) and --log-level."""
    parser.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: the environment's)")
    parser.add_argument("--network", action="store_true",
                        help="use DDS defaults (a real robot network) instead of the loopback profile")
    parser.add_argument("--log-level", default="INFO")


def shutdown() -> None:
    """``rclpy.shutdown`` if rclpy is initialised (safe to call twice, or when never started)."""
    rclpy = sys.modules.get("rclpy")
    if rclpy is not None and rclpy.ok():
        rclpy.try_shutdown()
