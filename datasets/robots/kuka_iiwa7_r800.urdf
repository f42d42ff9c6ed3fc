<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 7 R800, kinematic model for capl (links without meshes or inertia; each link drawn as a
  cylinder from its frame to the next joint, the sensor and the sponge as wider ones, for viewers).

  Written for capl from KUKA's published kinematic parameters (LBR iiwa 7 R800 specification):
  standard DH with all a = 0, d = (0.34, 0, 0.40, 0, 0.40, 0, 0.126) m,
  alpha = (-pi/2, pi/2, pi/2, -pi/2, -pi/2, pi/2, 0). The joint origins use the split common to
  public ROS descriptions: 0.15 / 0.19 / 0.21 / 0.19 / 0.21 / 0.19 + 0.0607 / 0.081 + 0.0607 /
  0.045 m (flange), all joint axes z. At q = 0 the flange is 1.266 m above iiwa_link_0.
  Position limits +-170, +-120, +-170, +-120, +-170, +-120, +-175 deg; velocity limits
  98, 98, 100, 130, 140, 180, 180 deg/s; torque limits 176, 176, 110, 110, 110, 40, 40 N m
  (values below in rad, rad/s, N m).

  Wiping tool (capl's modelling choice, not a published part): a force/torque sensor mounted
  on the flange, its measuring frame 0.035 m along the flange z axis, and a sponge whose contact
  face centre is d_S = 0.060 m further along z (the sensor-to-contact distance of §7.1). Tool
  axes coincide with the flange axes: z_T points out of the flange, into the surface.
  Chains: base -> *_link_ee (flange), -> wiping_tool_ft_sensor, -> wiping_tool_tip (contact).
-->
<robot name="kuka_iiwa7_r800">
  <material name="link"><color rgba="0.95 0.55 0.1 1"/></material>
  <material name="tool"><color rgba="0.3 0.3 0.35 1"/></material>
  <link name="iiwa_link_0">
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="iiwa_link_1">
    <visual>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.19"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="iiwa_link_2">
    <visual>
      <origin xyz="0 0.105 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.06" length="0.21"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="iiwa_link_3">
    <visual>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.19"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="iiwa_link_4">
    <visual>
      <origin xyz="0 0.105 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.06" length="0.21"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="iiwa_link_5">
    <visual>
      <origin xyz="0 0.03035 0.095" rpy="0 0.309225 1.5708"/>
      <geometry><cylinder radius="0.06" length="0.19946"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="iiwa_link_6">
    <visual>
      <origin xyz="0 0.0405 0.03035" rpy="0 0.92769 1.5708"/>
      <geometry><cylinder radius="0.06" length="0.10122"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="iiwa_link_7">
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.045"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="iiwa_link_ee">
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
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="1.7104226670" effort="176"/>
  </joint>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 0 0.19" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="1.7104226670" effort="176"/>
  </joint>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0.21 0" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="1.7453292520" effort="110"/>
  </joint>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0 0.19" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="2.2689280276" effort="110"/>
  </joint>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 0.21 0" rpy="-1.5707963267948966 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="2.4434609528" effort="110"/>
  </joint>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 0.0607 0.19" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="3.1415926536" effort="40"/>
  </joint>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0.081 0.0607" rpy="-1.5707963267948966 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261910" upper="3.0543261910" velocity="3.1415926536" effort="40"/>
  </joint>
  <joint name="iiwa_joint_ee" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="iiwa_link_ee"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>
  <joint name="wiping_tool_sensor_joint" type="fixed">
    <parent link="iiwa_link_ee"/>
    <child link="wiping_tool_ft_sensor"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
  </joint>
  <joint name="wiping_tool_tip_joint" type="fixed">
    <parent link="wiping_tool_ft_sensor"/>
    <child link="wiping_tool_tip"/>
    <origin xyz="0 0 0.060" rpy="0 0 0"/>
  </joint>
</robot>
