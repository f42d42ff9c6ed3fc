<?xml version="1.0"?>
<!--
  A hand or fingertip tracker expressed as a chain: three prismatic joints along the world x, y
  and z axes, so the joint positions are the tracked point's position (m) and the joint
  velocities its velocity (m/s). The tool frame "fingertip" keeps the world orientation, its
  z axis pointing up (away from a table the person touches from above). Limits: a 2 m cube and
  5 m/s, a hand's reach and speed.
-->
<robot name="tracker_xyz">
  <link name="world"/>
  <link name="tracker_x"/>
  <link name="tracker_y"/>
  <link name="fingertip"/>
  <joint name="x" type="prismatic">
    <parent link="world"/>
    <child link="tracker_x"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" velocity="5" effort="0"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="tracker_x"/>
    <child link="tracker_y"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" velocity="5" effort="0"/>
  </joint>
  <joint name="z" type="prismatic">
    <parent link="tracker_y"/>
    <child link="fingertip"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="5" effort="0"/>
  </joint>
</robot>
