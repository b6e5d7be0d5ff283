<!-- Scene: UR5 with wrist camera looking at the AprilTag target (docs/tag.md). -->
<mujoco model="scene_arm_apriltag">
  <include file="world.xml"/>
  <include file="ur5_arm.xml"/>
  <include file="target_apriltag.xml"/>
</mujoco>
