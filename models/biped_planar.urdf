<?xml version="1.0"?>
<!--
  Planar biped of the seed paper's Table I (torso, two femurs, two tibias, two feet; 6 actuated joints).
  Conventions (docs/method.md, "Conventions"): x forward, z up, every joint revolute about +y; q = 0 is every
  segment vertical with both feet flat. A positive rotation swings a hanging segment's lower end to -x.
  Inertias are about each link's CoM; Ixx = Izz = Iyy so the tensor is valid in any engine.
  Foot: ankle 0.08 m above the sole, heel 0.06 m behind and toe 0.20 m ahead of the ankle (0.26 m).
  Legs are drawn at y = +-0.1 m; the lateral offset does not enter the sagittal dynamics.
-->
<robot name="biped_planar">
  <material name="torso_grey"><color rgba="0.55 0.57 0.60 1"/></material>
  <material name="left_blue"><color rgba="0.12 0.38 0.85 1"/></material>
  <material name="right_orange"><color rgba="0.93 0.45 0.10 1"/></material>
  <material name="heel_dark"><color rgba="0.15 0.15 0.15 1"/></material>

  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.3125" rpy="0 0 0"/>
      <mass value="17.0"/>
      <inertia ixx="1.869" ixy="0" ixz="0" iyy="1.869" iyz="0" izz="1.869"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.3125" rpy="0 0 0"/>
      <geometry><box size="0.12 0.30 0.625"/></geometry>
      <material name="torso_grey"/>
    </visual>
  </link>

  <!-- left leg -->
  <joint name="left_hip" type="revolute">
    <parent link="torso"/><child link="left_femur"/>
    <origin xyz="0 0.1 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="400" velocity="20"/>
  </joint>
  <link name="left_femur">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.048" ixy="0" ixz="0" iyy="0.048" iyz="0" izz="0.048"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.4"/></geometry>
      <material name="left_blue"/>
    </visual>
  </link>
  <joint name="left_knee" type="revolute">
    <parent link="left_femur"/><child link="left_tibia"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="400" velocity="20"/>
  </joint>
  <link name="left_tibia">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <mass value="6.8"/>
      <inertia ixx="0.069" ixy="0" ixz="0" iyy="0.069" iyz="0" izz="0.069"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.4"/></geometry>
      <material name="left_blue"/>
    </visual>
  </link>
  <joint name="left_ankle" type="revolute">
    <parent link="left_tibia"/><child link="left_foot"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="400" velocity="20"/>
  </joint>
  <link name="left_foot">
    <inertial>
      <origin xyz="0.07 0 -0.04" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
    <visual>
      <origin xyz="0.07 0 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.26 0.09 0.08"/></geometry>
      <material name="left_blue"/>
    </visual>
    <visual>
      <origin xyz="-0.045 0 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.03 0.095 0.085"/></geometry>
      <material name="heel_dark"/>
    </visual>
    <collision>
      <origin xyz="0.07 0 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.26 0.09 0.08"/></geometry>
    </collision>
  </link>
  <joint name="left_sole_joint" type="fixed">
    <parent link="left_foot"/><child link="left_sole"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
  <link name="left_sole"/>

  <!-- right leg -->
  <joint name="right_hip" type="revolute">
    <parent link="torso"/><child link="right_femur"/>
    <origin xyz="0 -0.1 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="400" velocity="20"/>
  </joint>
  <link name="right_femur">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.048" ixy="0" ixz="0" iyy="0.048" iyz="0" izz="0.048"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.4"/></geometry>
      <material name="right_orange"/>
    </visual>
  </link>
  <joint name="right_knee" type="revolute">
    <parent link="right_femur"/><child link="right_tibia"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="400" velocity="20"/>
  </joint>
  <link name="right_tibia">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <mass value="6.8"/>
      <inertia ixx="0.069" ixy="0" ixz="0" iyy="0.069" iyz="0" izz="0.069"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.4"/></geometry>
      <material name="right_orange"/>
    </visual>
  </link>
  <joint name="right_ankle" type="revolute">
    <parent link="right_tibia"/><child link="right_foot"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="400" velocity="20"/>
  </joint>
  <link name="right_foot">
    <inertial>
      <origin xyz="0.07 0 -0.04" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
    <visual>
      <origin xyz="0.07 0 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.26 0.09 0.08"/></geometry>
      <material name="right_orange"/>
    </visual>
    <visual>
      <origin xyz="-0.045 0 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.03 0.095 0.085"/></geometry>
      <material name="heel_dark"/>
    </visual>
    <collision>
      <origin xyz="0.07 0 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.26 0.09 0.08"/></geometry>
    </collision>
  </link>
  <joint name="right_sole_joint" type="fixed">
    <parent link="right_foot"/><child link="right_sole"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
  <link name="right_sole"/>
</robot>
