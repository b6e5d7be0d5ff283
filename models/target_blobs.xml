<!-- Blob target of the paper's experiments (Section 7): four black blobs of different sizes in an
     irregular layout on a white plate, a second pattern for the low-resolution camera. Sites
     point_0..point_3 mark the blob centres, in feature order. -->
<mujoco model="target_blobs">
  <asset>
    <material name="plate_white" rgba="0.96 0.96 0.96 1" specular="0" shininess="0"/>
    <material name="blob_black" rgba="0.02 0.02 0.02 1" specular="0" shininess="0"/>
  </asset>
  <worldbody>
    <body name="target" pos="0.45 0 -0.47">
      <geom name="target_plate" type="box" size="0.45 0.45 0.005" pos="0 0 -0.0055" material="plate_white" contype="0" conaffinity="0"/>
      <geom name="blob_0" type="cylinder" size="0.024 0.00025" pos="-0.09 0.07 -0.00025" material="blob_black" contype="0" conaffinity="0"/>
      <geom name="blob_1" type="cylinder" size="0.018 0.00025" pos="0.1 0.08 -0.00025" material="blob_black" contype="0" conaffinity="0"/>
      <geom name="blob_2" type="cylinder" size="0.028 0.00025" pos="0.08 -0.09 -0.00025" material="blob_black" contype="0" conaffinity="0"/>
      <geom name="blob_3" type="cylinder" size="0.02 0.00025" pos="-0.07 -0.06 -0.00025" material="blob_black" contype="0" conaffinity="0"/>
      <site name="point_0" pos="-0.09 0.07 0" size="0.003" group="4"/>
      <site name="point_1" pos="0.1 0.08 0" size="0.003" group="4"/>
      <site name="point_2" pos="0.08 -0.09 0" size="0.003" group="4"/>
      <site name="point_3" pos="-0.07 -0.06 0" size="0.003" group="4"/>
    </body>
  </worldbody>
</mujoco>
