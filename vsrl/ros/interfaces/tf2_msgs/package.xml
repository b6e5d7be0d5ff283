<?xml version="1.0"?>
<!-- The one message of ROS 2's tf2_msgs that vsrl publishes (/tf), for environments whose ROS
     comes from the package index, which has no tf2_msgs. Built by
     `python -m vsrl.ros build-interfaces` (vsrl/ros/build_interfaces.py). The name, the version
     of Jazzy's tf2_msgs and the message definition are kept, so that the type and its hash are
     those of a ROS installation's tf2_msgs. -->
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>tf2_msgs/TFMessage alone, built for vsrl's ROS 2 bridge</description>
  <maintainer email="vsrl@example.org">vsrl</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
