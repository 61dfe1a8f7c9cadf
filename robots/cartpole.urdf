<?xml version="1.0"?>
<!-- Pendulum on a cart (the paper's PoC). Cart of mass M = 0.2 kg on a prismatic joint "cart"
     along world x (the paper's s [m]); a point bob of mass m = 0.2038735983690112 kg on a
     massless rod of length l = 0.5 m, revolute joint "pole" about world y (the paper's phi
     [rad], phi = 0 upright, phi = pi hanging down).
     Pinocchio's q is (s, phi). With g = 9.81 m/s^2 the paper's constants are
       alpha = m l^2 = 0.0509684 kg m^2, beta = m l = 0.1019368 kg m,
       gamma = M + m = 0.4038736 kg,     D = -m g l = -1.0 J,
     so the upright rest state has energy -D = 1 J (the level E* = 1 of the paper), and
     M/m = 0.981 < kappa = 1.2: the controlled-Lagrangian metric of case b) makes the upright state
     a centre only for kappa > M/m (its determinant there, m l^2 (M - kappa m), must be negative). -->
<robot name="cartpole">
  <link name="world"/>
  <link name="cart">
    <inertial><mass value="0.2"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="pole">
    <inertial>
      <origin xyz="0 0 0.5"/>
      <mass value="0.2038735983690112"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="cart" type="prismatic">
    <parent link="world"/><child link="cart"/>
    <origin xyz="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="10"/>
  </joint>
  <joint name="pole" type="revolute">
    <parent link="cart"/><child link="pole"/>
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-12.6" upper="12.6" effort="0" velocity="50"/>
  </joint>
</robot>
