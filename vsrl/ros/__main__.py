"""`python -m vsrl.ros COMMAND ...` (also `vsrl ros COMMAND ...`): vsrl over ROS 2 (docs/ros.md).

    python -m vsrl.ros sim TASK.toml [--mode lockstep|realtime] [--set K=V] [--seed N] [--network]
    python -m vsrl.ros build-interfaces [--force] [--prefix P]   # tf2_msgs, for /tf

Every command loads vsrl's loopback-only DDS profile (vsrl/ros/network.py) before rclpy starts,
unless ``--network`` is given. Exit codes: 0 stopped cleanly (Ctrl-C / SIGTERM), 2 bad input;
a command's own codes otherwise.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

#: command -> (module with main(argv), summary).
COMMANDS = {
    "sim": ("vsrl.ros.sim_node", ("a task's scene as a ROS 2 robot (image, camera_info, joints, "
                                  "pose; takes optical-frame twists)")),
    "build-interfaces": ("vsrl.ros.build_interfaces",
                         "build tf2_msgs/TFMessage (for /tf) into this environment"),
}
#: commands added by later parts (vsrl ros servo, vsrl ros bench) register here if present.
for _name, _module, _summary in (
        ("servo", "vsrl.ros.servo_node", "any vsrl controller as a ROS 2 node"),):
    if importlib.util.find_spec(_module) is not None:
        COMMANDS[_name] = (_module, _summary)


def usage() -> str:
    lines = ["usage: python -m vsrl.ros COMMAND [ARGS ...]", "", "commands:"]
    width = max(map(len, COMMANDS))
    lines += [f"  {name:<{width}} {summary}" for name, (_, summary) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["-h"], ["--help"], []):
        print(usage(), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    if argv[0] not in COMMANDS:
        print(f"{usage()}\n\nerror: unknown command {argv[0]!r}", file=sys.stderr)
        return 2
    if _rclpy_missing():
        print("error: vsrl ros needs ROS 2's Python client (rclpy is not installed): "
              "pip install -e '.[ros]'", file=sys.stderr)
        return 2
    return importlib.import_module(COMMANDS[argv[0]][0]).main(argv[1:])


def _rclpy_missing() -> bool:
    """rclpy cannot be found (looked up without importing it: only vsrl.ros.network imports
    it, after the loopback profile is set)."""
    try:
        return importlib.util.find_spec("rclpy") is None
    except (ImportError, ValueError):  # ValueError: a None entry in sys.modules
        return True

if __name__ == "__main__":
    sys.exit(main())
