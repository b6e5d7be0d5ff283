<!-- Scene: free-flying camera looking at the four-point target. -->
<mujoco model="scene_free_points">
  <include file="world.xml"/>
  <include file="free_camera.xml"/>
  <include file="target_points.xml"/>
</mujoco>
