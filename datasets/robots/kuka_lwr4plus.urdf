<?xml version="1.0"?>
<!--
  KUKA LWR 4+, kinematic model for capl (links without meshes or inertia; each link drawn as a
  cylinder from its frame to the next joint, the sensor and the sponge as wider ones, for viewers).

  Written for capl from the published LWR 4+ segment lengths: base to joint 2 0.3105 m
  (0.11 + 0.2005), joint 2 to joint 4 0.40 m (0.20 + 0.20), joint 4 to joint 6 0.39 m
  (0.20 + 0.19), joint 6 to flange 0.078 m; joint axes z, -y, z, y, z, -y, z as in public
  descriptions; all link frames aligned with the base at q = 0, where the flange is 1.1785 m above
  lwr_link_0. Position limits +-170 (joints 1, 3, 5, 7) and +-120 (joints 2, 4, 6) deg; velocity
  limits 110, 110, 128, 128, 204, 184, 184 deg/s; torque limits 176, 176, 100, 100, 100, 38, 38 N m
  (values below in rad, rad/s, N m). The paper's authors simulate the arm with DH
  d = (0.31, 0, 0.4, 0, 0.39, 0, 0.078), which differs from these published lengths by 5 mm at
  the base.

  Wiping tool (capl's modelling choice, not a published part): a force/torque sensor mounted
  on the flange, its measuring frame 0.035 m along the flange z axis, and a sponge whose contact
  face centre is d_S = 0.060 m further along z (the sensor-to-contact distance of §7.1). Tool
  axes coincide with the flange axes: z_T points out of the flange, into the surface.
  Chains: base -> *_link_ee (flange), -> wiping_tool_ft_sensor, -> wiping_tool_tip (contact).
-->
<robot name="kuka_lwr4plus">
  <material name="link"><color rgba="0.95 0.55 0.1 1"/></material>
  <material name="tool"><color rgba="0.3 0.3 0.35 1"/></material>
  <link name="lwr_link_0">
    <visual>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.11"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="lwr_link_1">
    <visual>
      <origin xyz="0 0 0.10025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2005"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="lwr_link_2">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="lwr_link_3">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="lwr_link_4">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="lwr_link_5">
    <visual>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.19"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="lwr_link_6"/>
  <link name="lwr_link_7">
    <visual>
      <origin xyz="0 0 0.039" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.078"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="lwr_link_ee">
    <visual>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.054" length="0.035"/></geometry>
      <material name="tool"/>
    </visual>
  </link>
  <link name="wiping_tool_ft_sensor">
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.072" length="0.06"/></geometry>
      <material name="tool"/>
    </visual>
  </link>
  <link name="wiping_tool_tip"/>
  <joint name="lwr_joint_1" type="revolute">
    <parent link="lwr_link_0"/>
    <child link="lwr_link_1"/>
    <origin xyz="0 0 0.11" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="1.9198621772" effort="176"/>
  </joint>
  <joint name="lwr_joint_2" type="revolute">
    <parent link="lwr_link_1"/>
    <child link="lwr_link_2"/>
    <origin xyz="0 0 0.2005" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="1.9198621772" effort="176"/>
  </joint>
  <joint name="lwr_joint_3" type="revolute">
    <parent link="lwr_link_2"/>
    <child link="lwr_link_3"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="2.2340214426" effort="100"/>
  </joint>
  <joint name="lwr_joint_4" type="revolute">
    <parent link="lwr_link_3"/>
    <child link="lwr_link_4"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="2.2340214426" effort="100"/>
  </joint>
  <joint name="lwr_joint_5" type="revolute">
    <parent link="lwr_link_4"/>
    <child link="lwr_link_5"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="3.5604716741" effort="100"/>
  </joint>
  <joint name="lwr_joint_6" type="revolute">
    <parent link="lwr_link_5"/>
    <child link="lwr_link_6"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="3.2114058237" effort="38"/>
  </joint>
  <joint name="lwr_joint_7" type="revolute">
    <parent link="lwr_link_6"/>
    <child link="lwr_link_7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="3.2114058237" effort="38"/>
  </joint>
  <joint name="lwr_joint_ee" type="fixed">
    <parent link="lwr_link_7"/>
    <child link="lwr_link_ee"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
  </joint>
  <joint name="wiping_tool_sensor_joint" type="fixed">
    <parent link="lwr_link_ee"/>
    <child link="wiping_tool_ft_sensor"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
  </joint>
  <joint name="wiping_tool_tip_joint" type="fixed">
    <parent link="wiping_tool_ft_sensor"/>
    <child link="wiping_tool_tip"/>
    <origin xyz="0 0 0.060" rpy="0 0 0"/>
  </joint>
</robot>
