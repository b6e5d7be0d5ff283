<!-- AprilTag target: a printed tag (tag36h11 id 0 by default) on the white plate of the
     four-point target. The tag's outer black square is the paper's 0.2 m square: sites
     point_0..point_3 mark its corners, at the disc centres of target_points.xml, in the tag's
     corner order (top-left, top-right, bottom-right, bottom-left of the printed marker), so the
     geometry of Tables 1-2 is the paper's. The sheet "tag_sheet" (0.25 m: the square and a
     2.5 cm white quiet zone) carries the texture "tag_print"; this file holds a plain white
     stand-in, and vsrl prints the tag into it when it compiles the scene
     (vsrl.vision.tag.print_into, from scene.tag_family and scene.tag_id). docs/tag.md. -->
<mujoco model="target_apriltag">
  <asset>
    <material name="plate_white" rgba="0.96 0.96 0.96 1" specular="0" shininess="0"/>
    <texture name="tag_print" type="2d" builtin="flat" width="320" height="320" rgb1="0.96 0.96 0.96"/>
    <material name="tag_print" texture="tag_print" rgba="1 1 1 1" specular="0" shininess="0"/>
  </asset>
  <worldbody>
    <body name="target" pos="0.45 0 -0.47">
      <geom name="target_plate" type="box" size="0.45 0.45 0.005" pos="0 0 -0.0055" material="plate_white" contype="0" conaffinity="0"/>
      <geom name="tag_sheet" type="box" size="0.125 0.125 0.00025" pos="0 0 -0.00025" material="tag_print" contype="0" conaffinity="0"/>
      <site name="point_0" pos="-0.1 0.1 0" size="0.003" group="4"/>
      <site name="point_1" pos="0.1 0.1 0" size="0.003" group="4"/>
      <site name="point_2" pos="0.1 -0.1 0" size="0.003" group="4"/>
      <site name="point_3" pos="-0.1 -0.1 0" size="0.003" group="4"/>
    </body>
  </worldbody>
</mujoco>
