<!-- Scene: free-flying camera looking at the AprilTag target (docs/tag.md). -->
<mujoco model="scene_free_apriltag">
  <include file="world.xml"/>
  <include file="free_camera.xml"/>
  <include file="target_apriltag.xml"/>
</mujoco>
