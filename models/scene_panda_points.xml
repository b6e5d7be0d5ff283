<!-- Scene: Franka Panda with wrist camera looking at the four-point target. The Panda's base stands
     at the world origin on world.xml's pedestal, where the UR5's does: from there the desired
     pose and the starts of Tables 1-2 are reached with condition numbers under 9 (models/README.md). -->
<mujoco model="scene_panda_points">
  <include file="world.xml"/>
  <include file="panda_arm.xml"/>
  <include file="target_points.xml"/>
</mujoco>
