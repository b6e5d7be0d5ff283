<!-- Four-point target of the paper's simulations (Section 6): four black discs on a white plate.
     Sites point_0..point_3 mark the disc centres (the 3D points that are projected); their
     order is the feature order everywhere in vsrl. Paper frame o: the centres are at
     x_o = 0.7/0.9, y_o = -0.7/-0.5, z_o = 0.5 (see world.xml). -->
<mujoco model="target_points">
  <asset>
    <material name="plate_white" rgba="0.96 0.96 0.96 1" specular="0" shininess="0"/>
    <material name="disc_black" rgba="0.02 0.02 0.02 1" specular="0" shininess="0"/>
  </asset>
  <worldbody>
    <body name="target" pos="0.45 0 -0.47">
      <geom name="target_plate" type="box" size="0.45 0.45 0.005" pos="0 0 -0.0055" material="plate_white" contype="0" conaffinity="0"/>
      <geom name="disc_0" type="cylinder" size="0.015 0.00025" pos="-0.1 0.1 -0.00025" material="disc_black" contype="0" conaffinity="0"/>
      <geom name="disc_1" type="cylinder" size="0.015 0.00025" pos="0.1 0.1 -0.00025" material="disc_black" contype="0" conaffinity="0"/>
      <geom name="disc_2" type="cylinder" size="0.015 0.00025" pos="0.1 -0.1 -0.00025" material="disc_black" contype="0" conaffinity="0"/>
      <geom name="disc_3" type="cylinder" size="0.015 0.00025" pos="-0.1 -0.1 -0.00025" material="disc_black" contype="0" conaffinity="0"/>
      <site name="point_0" pos="-0.1 0.1 0" size="0.003" group="4"/>
      <site name="point_1" pos="0.1 0.1 0" size="0.003" group="4"/>
      <site name="point_2" pos="0.1 -0.1 0" size="0.003" group="4"/>
      <site name="point_3" pos="-0.1 -0.1 0" size="0.003" group="4"/>
    </body>
  </worldbody>
</mujoco>
