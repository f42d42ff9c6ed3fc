<?xml version="1.0"?>
<!--
  A 6-DoF arm with the kinematics of a Universal Robots UR5 (the joint origins of the
  ROS-Industrial ur_description: d1 = 0.089159, a2 = 0.425, a3 = 0.39225, d4 = 0.10915,
  d5 = 0.09465, d6 = 0.0823 m), written for capl's tests of chains other than the KUKAs: links
  without meshes or inertia, and a 0.1 m wiping tool on the flange (tool z out of the flange).
-->
<robot name="ur5_like">
  <link name="base_link"/>
  <link name="shoulder_link"/>
  <link name="upper_arm_link"/>
  <link name="forearm_link"/>
  <link name="wrist_1_link"/>
  <link name="wrist_2_link"/>
  <link name="wrist_3_link"/>
  <link name="tool0"/>
  <link name="wiping_tool_tip"/>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.15" effort="150"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.570796327 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.15" effort="150"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.15" effort="150"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.570796327 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <joint name="wrist_3_tool0" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/>
    <origin xyz="0 0.0823 0" rpy="-1.570796327 0 0"/>
  </joint>
  <joint name="tool0_wiping_tool_tip" type="fixed">
    <parent link="tool0"/><child link="wiping_tool_tip"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
</robot>
