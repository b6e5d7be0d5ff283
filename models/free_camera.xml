<!-- The paper's free-flying camera (its Matlab simulation): a mocap body whose frame is the
     optical frame c, moved kinematically by integrating the commanded twist. -->
<mujoco model="free_camera">
  <worldbody>
    <body name="free_camera" mocap="true" pos="0.45 0 0.03" quat="0 1 0 0">
      <geom name="free_camera_housing" type="box" size="0.025 0.02 0.02" pos="0 0 -0.03" rgba="0.08 0.08 0.08 1" contype="0" conaffinity="0"/>
      <site name="optical_frame" size="0.004" group="4"/>
      <camera name="wrist_camera" quat="0 1 0 0" fovy="45" resolution="640 480"/>
    </body>
  </worldbody>
</mujoco>
