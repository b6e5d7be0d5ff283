<!-- Scene: free-flying camera looking at the blob target. -->
<mujoco model="scene_free_blobs">
  <include file="world.xml"/>
  <include file="free_camera.xml"/>
  <include file="target_blobs.xml"/>
</mujoco>
