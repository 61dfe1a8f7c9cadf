<?xml version="1.0"?>
<!-- A 1 kg point mass in a vertical plane: two prismatic joints.
     Joint "x" slides along world x; joint "y" slides along world z, so Pinocchio's gravity
     (0, 0, -9.81) acts on the paper's y coordinate: the plant is  x'' = u_x,  y'' = u_y - g.
     Used by the landing example (f = ln y). Limits are wide; the maps, not the URDF limits,
     define the allowed region. -->
<robot name="point_mass_vertical">
  <link name="base"/>
  <link name="slider_x">
    <inertial><mass value="0.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="mass">
    <inertial><mass value="1.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <joint name="x" type="prismatic">
    <parent link="base"/><child link="slider_x"/>
    <origin xyz="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-100" upper="100" effort="1000" velocity="100"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="slider_x"/><child link="mass"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-100" upper="100" effort="1000" velocity="100"/>
  </joint>
</robot>
