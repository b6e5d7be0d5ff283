<!-- Scene: UR5 with wrist camera looking at the blob target. -->
<mujoco model="scene_arm_blobs">
  <include file="world.xml"/>
  <include file="ur5_arm.xml"/>
  <include file="target_blobs.xml"/>
</mujoco>
