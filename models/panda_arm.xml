<!-- Franka Emika Panda (7 DOF) with an eye-in-hand wrist camera on its flange. Kinematics and
     inertias converted from example-robot-data's panda_description/urdf/panda.urdf (see
     README.md in this folder); the hand and its two finger joints are left out, the camera is
     the tool. Mesh files are resolved at load time: vsrl.sim.assets points the "panda/" paths
     at the installed example-robot-data package, so no install path is written here. The base
     sits at this file's origin, which the scenes leave at the world origin, on the pedestal of
     world.xml like the UR5 (scene_panda_*.xml). -->
<mujoco model="panda_arm">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <mesh name="panda_link0" file="panda/collision/link0.stl"/>
    <mesh name="panda_link1" file="panda/collision/link1.stl"/>
    <mesh name="panda_link2" file="panda/collision/link2.stl"/>
    <mesh name="panda_link3" file="panda/collision/link3.stl"/>
    <mesh name="panda_link4" file="panda/collision/link4.stl"/>
    <mesh name="panda_link5" file="panda/collision/link5.stl"/>
    <mesh name="panda_link6" file="panda/collision/link6.stl"/>
    <mesh name="panda_link7" file="panda/collision/link7.stl"/>
    <material name="panda_white" rgba="0.92 0.92 0.9 1"/>
    <material name="panda_dark" rgba="0.2 0.2 0.22 1"/>
    <material name="panda_camera_black" rgba="0.08 0.08 0.08 1"/>
  </asset>

  <default>
    <default class="panda">
      <!-- Armature keeps the velocity servo stiff and the implicit integrator stable; damping is
           low because it slows the servo's steady state by damping / (kv + damping). -->
      <joint armature="0.1" damping="0.1"/>
      <geom type="mesh" contype="0" conaffinity="0" group="1" material="panda_white"/>
      <!-- Joint speed limits of the URDF: 2.175 rad/s on joints 1-4, 2.61 rad/s on 5-7; force
           ranges are its effort limits (87 / 12 N m). The gains keep the servo out of its force
           limit for velocity changes up to ~0.4 rad/s (87/200, 12/30): once the force clamps, the
           implicit integrator still assumes the full kv and the 50 ms step rings, then diverges.
           Time constants (M + armature) / kv stay a few ms, well under the 50 ms step. -->
      <default class="panda_large">
        <velocity kv="200" forcerange="-87 87" ctrlrange="-2.175 2.175"/>
      </default>
      <default class="panda_small">
        <velocity kv="30" forcerange="-12 12" ctrlrange="-2.61 2.61"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="panda_link0" childclass="panda">
      <inertial pos="-0.041018 -0.00014 0.049974" mass="0.629769"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-07 0.00015 8.2299e-06"/>
      <geom name="panda_link0_mesh" mesh="panda_link0" material="panda_dark"/>
      <body name="panda_link1" pos="0 0 0.333" gravcomp="1">
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="panda_joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom name="panda_link1_mesh" mesh="panda_link1"/>
        <body name="panda_link2" quat="0.707107 -0.707107 0 0" gravcomp="1">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="panda_joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom name="panda_link2_mesh" mesh="panda_link2"/>
          <body name="panda_link3" pos="0 -0.316 0" quat="0.707107 0.707107 0 0" gravcomp="1">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="panda_joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom name="panda_link3_mesh" mesh="panda_link3"/>
            <body name="panda_link4" pos="0.0825 0 0" quat="0.707107 0.707107 0 0" gravcomp="1">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="panda_joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom name="panda_link4_mesh" mesh="panda_link4"/>
              <body name="panda_link5" pos="-0.0825 0.384 0" quat="0.707107 -0.707107 0 0" gravcomp="1">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="panda_joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom name="panda_link5_mesh" mesh="panda_link5"/>
                <body name="panda_link6" quat="0.707107 0.707107 0 0" gravcomp="1">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="panda_joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom name="panda_link6_mesh" mesh="panda_link6"/>
                  <body name="panda_link7" pos="0.088 0 0" quat="0.707107 0.707107 0 0" gravcomp="1">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="panda_joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom name="panda_link7_mesh" mesh="panda_link7" material="panda_dark"/>
                    <!-- The URDF's panda_link8: the flange, 0.107 m along the joint-7 axis. -->
                    <site name="flange" pos="0 0 0.107" size="0.005" group="4"/>
                    <!-- Camera housing between the flange and the optical centre; it stays behind
                         the optical centre so it never enters the view. -->
                    <geom name="camera_housing" type="box" size="0.025 0.018 0.02" pos="0 0 0.127"
                          material="panda_camera_black"/>
                    <!-- Optical frame c (x right, y down, z forward along the flange axis), 0.04 m
                         past the flange. Pinocchio sees this site as a frame. -->
                    <site name="optical_frame" pos="0 0 0.147" size="0.004" group="4"/>
                    <!-- MuJoCo cameras look along their -z with y up: the optical frame turned by
                         pi about its x axis. -->
                    <camera name="wrist_camera" pos="0 0 0.147" quat="0 1 0 0"
                            fovy="45" resolution="640 480"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <keyframe>
    <!-- Camera at the desired pose of Tables 1-2 (0.5 m above the target, looking down), the
         base at the world origin as in scene_panda_*.xml: the planar posture q1 = q3 = q5 =
         q7 = 0 (joint centres), elbow up, flange pointing down. -->
    <key name="home" qpos="0 0.583424 0 -2.461795 0 3.045219 0"/>
  </keyframe>

  <actuator>
    <velocity name="panda_joint1_velocity" joint="panda_joint1" class="panda_large"/>
    <velocity name="panda_joint2_velocity" joint="panda_joint2" class="panda_large"/>
    <velocity name="panda_joint3_velocity" joint="panda_joint3" class="panda_large"/>
    <velocity name="panda_joint4_velocity" joint="panda_joint4" class="panda_large"/>
    <velocity name="panda_joint5_velocity" joint="panda_joint5" class="panda_small"/>
    <velocity name="panda_joint6_velocity" joint="panda_joint6" class="panda_small"/>
    <velocity name="panda_joint7_velocity" joint="panda_joint7" class="panda_small"/>
  </actuator>
</mujoco>
