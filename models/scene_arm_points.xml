<!-- Scene: UR5 with wrist camera looking at the four-point target. -->
<mujoco model="scene_arm_points">
  <include file="world.xml"/>
  <include file="ur5_arm.xml"/>
  <include file="target_points.xml"/>
</mujoco>
