"""Default ROS names shared by the sim node and the servo node (docs/ros.md, "Topics").

Each is a ROS parameter of the node that uses it (``--ros-args -p image_topic:=/my/image``) and
a command-line option, so a node can point at a real driver instead.

The names follow the common drivers: a camera publishes ``<camera>/image_raw`` and
``<camera>/camera_info`` (image_transport's convention, as visp_ros and the usb/realsense
drivers do); joints go on ``/joint_states``; MoveIt Servo takes ``geometry_msgs/TwistStamped``
on ``/servo_node/delta_twist_cmds``; tf's optical frames end in ``_optical_frame`` (REP 103:
x right, y down, z forward, vsrl's optical frame ``c``).
"""

from __future__ import annotations

#: the scene's camera (vsrl.sim.rendering.CAMERA_NAME).
CAMERA = "wrist_camera"
#: tf frame of the camera's optical frame c (x right, y down, z forward).
OPTICAL_FRAME = f"{CAMERA}_optical_frame"
#: tf frame the camera pose is given in: the MuJoCo world w.
WORLD_FRAME = "world"

IMAGE = f"/{CAMERA}/image_raw"
CAMERA_INFO = f"/{CAMERA}/camera_info"
JOINT_STATES = "/joint_states"
#: MoveIt Servo's Cartesian command topic (node servo_node, topic ~/delta_twist_cmds).
TWIST_COMMAND = "/servo_node/delta_twist_cmds"
CLOCK = "/clock"
TF = "/tf"
#: the camera pose as one geometry_msgs/TransformStamped (world -> optical frame), for
#: installations without tf2_msgs (not on the package index that the `ros` extra uses).
CAMERA_POSE = "/vsrl/camera_pose"
#: std_msgs/String: the sim's episode status after each observation (e.g. "running 12").
SIM_STATUS = "/vsrl_sim/status"
#: std_srvs/Trigger: reset the sim's episode.
SIM_RESET = "/vsrl_sim/reset"
