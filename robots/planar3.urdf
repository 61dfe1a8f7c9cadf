<?xml version="1.0"?>
<!-- A planar three-link arm in the vertical x-z plane (gravity acts on every joint).
     Links: 0.4 m / 0.3 m / 0.2 m, masses 2.0 / 1.5 / 0.8 kg, slender-rod inertias. -->
<robot name="planar3">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.2 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02767" iyz="0" izz="0.02767"/>
    </inertial>
    <visual><origin xyz="0.2 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.03" length="0.4"/></geometry></visual>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.15 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.01163" iyz="0" izz="0.01163"/>
    </inertial>
    <visual><origin xyz="0.15 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.025" length="0.3"/></geometry></visual>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.1 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.00287" iyz="0" izz="0.00287"/>
    </inertial>
    <visual><origin xyz="0.1 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.02" length="0.2"/></geometry></visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="40.0" velocity="3.0"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="20.0" velocity="4.0"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" effort="8.0" velocity="5.0"/>
  </joint>
</robot>
