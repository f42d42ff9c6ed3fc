<?xml version="1.0"?>
<!--
  A 6-DoF arm with the kinematics of a Universal Robots UR5 (the joint origins of the
  ROS-Industrial ur_description: d1 = 0.089159, a2 = 0.425, a3 = 0.39225, d4 = 0.10915,
  d5 = 0.09465, d6 = 0.0823 m), written for capl's tests of chains other than the KUKAs: links
  without meshes or inertia (each link drawn as a cylinder to the next joint, for viewers), and
  a 0.1 m wiping tool on the flange (tool z out of the flange).
-->
<robot name="ur5_like">
  <material name="link"><color rgba="0.95 0.55 0.1 1"/></material>
  <material name="tool"><color rgba="0.3 0.3 0.35 1"/></material>
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.0445795" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.089159"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="shoulder_link">
    <visual>
      <origin xyz="0 0.067925 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.05" length="0.13585"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="upper_arm_link">
    <visual>
      <origin xyz="0 -0.05985 0.2125" rpy="0 0.274535 -1.5708"/>
      <geometry><cylinder radius="0.05" length="0.441535"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="forearm_link">
    <visual>
      <origin xyz="0 0 0.196125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.39225"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="wrist_1_link">
    <visual>
      <origin xyz="0 0.0465 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.05" length="0.093"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="wrist_2_link">
    <visual>
      <origin xyz="0 0 0.047325" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.09465"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="wrist_3_link">
    <visual>
      <origin xyz="0 0.04115 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.05" length="0.0823"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="tool0">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
      <material name="tool"/>
    </visual>
  </link>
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
