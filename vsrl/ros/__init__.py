"""vsrl over ROS 2: the simulator as a ROS 2 robot (`vsrl ros sim`) and vsrl's controllers as
ROS 2 nodes (`vsrl ros servo`); docs/ros.md.

A layer above servo and rl, below the entry points. Needs the optional `ros` extra
(`pip install -e '.[ros]'`). Every module here imports rclpy only through
`vsrl.ros.network`, which first puts the loopback-only DDS profile in force; importing
`vsrl.ros` itself imports neither rclpy nor MuJoCo.
"""
