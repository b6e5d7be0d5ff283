<!-- UR5 arm with an eye-in-hand wrist camera. Kinematics and inertias converted from
     example-robot-data's ur_description/urdf/ur5_robot.urdf (see README.md in this folder).
     Mesh files are resolved at load time: vsrl.sim.assets sets meshdir to the installed
     example-robot-data package, so no install path is written here. -->
<mujoco model="ur5_arm">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <mesh name="base" file="ur5/collision/base.stl"/>
    <mesh name="shoulder" file="ur5/collision/shoulder.stl"/>
    <mesh name="upperarm" file="ur5/collision/upperarm.stl"/>
    <mesh name="forearm" file="ur5/collision/forearm.stl"/>
    <mesh name="wrist1" file="ur5/collision/wrist1.stl"/>
    <mesh name="wrist2" file="ur5/collision/wrist2.stl"/>
    <mesh name="wrist3" file="ur5/collision/wrist3.stl"/>
    <material name="ur_grey" rgba="0.62 0.64 0.68 1"/>
    <material name="ur_blue" rgba="0.35 0.55 0.75 1"/>
    <material name="camera_black" rgba="0.08 0.08 0.08 1"/>
  </asset>

  <default>
    <default class="ur5">
      <!-- Armature and damping keep the velocity servo stiff and the implicit integrator stable. -->
      <joint armature="0.1" damping="1.0"/>
      <geom type="mesh" contype="0" conaffinity="0" group="1" material="ur_grey"/>
      <default class="ur5_large">
        <velocity kv="800" forcerange="-150 150" ctrlrange="-3.14159 3.14159"/>
      </default>
      <default class="ur5_small">
        <velocity kv="200" forcerange="-28 28" ctrlrange="-3.14159 3.14159"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="ur5">
      <geom name="base_mesh" mesh="base" material="ur_blue"/>
      <body name="shoulder_link" pos="0 0 0.089159" gravcomp="1">
        <inertial pos="0 0 0" mass="3.7" diaginertia="0.0102675 0.0102675 0.00666"/>
        <joint name="shoulder_pan_joint" axis="0 0 1" range="-6.28319 6.28319"/>
        <geom name="shoulder_mesh" mesh="shoulder" material="ur_blue"/>
        <body name="upper_arm_link" pos="0 0.13585 0" quat="0.707107 0 0.707107 0" gravcomp="1">
          <inertial pos="0 0 0.28" mass="8.393" diaginertia="0.226891 0.226891 0.0151074"/>
          <joint name="shoulder_lift_joint" axis="0 1 0" range="-6.28319 6.28319"/>
          <geom name="upper_arm_mesh" mesh="upperarm"/>
          <body name="forearm_link" pos="0 -0.1197 0.425" gravcomp="1">
            <inertial pos="0 0 0.25" mass="2.275" diaginertia="0.0494433 0.0494433 0.004095"/>
            <joint name="elbow_joint" axis="0 1 0" range="-3.14159 3.14159"/>
            <geom name="forearm_mesh" mesh="forearm"/>
            <body name="wrist_1_link" pos="0 0 0.39225" quat="0.707107 0 0.707107 0" gravcomp="1">
              <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="1.219" diaginertia="0.21942 0.111173 0.111173"/>
              <joint name="wrist_1_joint" axis="0 1 0" range="-6.28319 6.28319"/>
              <geom name="wrist_1_mesh" mesh="wrist1" material="ur_blue"/>
              <body name="wrist_2_link" pos="0 0.093 0" gravcomp="1">
                <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="1.219" diaginertia="0.21942 0.111173 0.111173"/>
                <joint name="wrist_2_joint" axis="0 0 1" range="-6.28319 6.28319"/>
                <geom name="wrist_2_mesh" mesh="wrist2" material="ur_blue"/>
                <body name="wrist_3_link" pos="0 0 0.09465" gravcomp="1">
                  <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.1879" diaginertia="0.033822 0.0171365 0.0171365"/>
                  <joint name="wrist_3_joint" axis="0 1 0" range="-6.28319 6.28319"/>
                  <geom name="wrist_3_mesh" mesh="wrist3"/>
                  <!-- tool0 of the URDF: 0.0823 m along +y of wrist_3_link, z along the tool axis. -->
                  <site name="tool0" pos="0 0.0823 0" quat="0.707107 -0.707107 0 0" size="0.005" group="4"/>
                  <!-- Camera housing between the flange and the optical centre; it stays behind
                       the optical centre so it never enters the view. -->
                  <geom name="camera_housing" type="box" size="0.025 0.018 0.02" pos="0 0.1023 0"
                        quat="0.707107 -0.707107 0 0" material="camera_black"/>
                  <!-- Optical frame c (x right, y down, z forward along the tool axis), 0.04 m past
                       the flange. Pinocchio sees this site as a frame. -->
                  <site name="optical_frame" pos="0 0.1223 0" quat="0.707107 -0.707107 0 0" size="0.004" group="4"/>
                  <!-- MuJoCo cameras look along their -z with y up: the optical frame turned by pi
                       about its x axis. -->
                  <camera name="wrist_camera" pos="0 0.1223 0" quat="0.707107 0.707107 0 0"
                          fovy="45" resolution="640 480"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <keyframe>
    <!-- Camera at the desired pose of Tables 1-2 (0.5 m above the target, looking down). -->
    <key name="home" qpos="-0.245 -1.23 2.266 -2.607 -1.571 -1.816"/>
  </keyframe>

  <actuator>
    <velocity name="shoulder_pan_velocity" joint="shoulder_pan_joint" class="ur5_large"/>
    <velocity name="shoulder_lift_velocity" joint="shoulder_lift_joint" class="ur5_large"/>
    <velocity name="elbow_velocity" joint="elbow_joint" class="ur5_large"/>
    <velocity name="wrist_1_velocity" joint="wrist_1_joint" class="ur5_small"/>
    <velocity name="wrist_2_velocity" joint="wrist_2_joint" class="ur5_small"/>
    <velocity name="wrist_3_velocity" joint="wrist_3_joint" class="ur5_small"/>
  </actuator>
</mujoco>
