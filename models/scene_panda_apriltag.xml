<!-- Scene: Franka Panda with wrist camera looking at the AprilTag target (docs/tag.md); the
     Panda stands where it does in scene_panda_points.xml. -->
<mujoco model="scene_panda_apriltag">
  <include file="world.xml"/>
  <include file="panda_arm.xml"/>
  <include file="target_apriltag.xml"/>
</mujoco>
