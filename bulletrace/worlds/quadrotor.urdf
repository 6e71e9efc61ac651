<?xml version="1.0"?>
<!-- Racing quadrotor, X configuration: 1.0 kg, 0.17 m arms, inertia from Flightmare's
     default. Body frame: x forward, y left, z up; rotors at (±0.1202, ±0.1202, 0).
     Rotor thrusts, motor lag and the rate controller live in bulletrace/quadrotor.py. -->
<robot name="quadrotor">
  <material name="body"><color rgba="0.15 0.15 0.18 1"/></material>
  <material name="prop"><color rgba="0.8 0.8 0.85 0.6"/></material>
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.0021" iyz="0" izz="0.0043"/>
    </inertial>
    <visual><geometry><box size="0.14 0.08 0.05"/></geometry><material name="body"/></visual>
    <visual><origin rpy="0 0 0.7854"/><geometry><box size="0.34 0.02 0.015"/></geometry><material name="body"/></visual>
    <visual><origin rpy="0 0 -0.7854"/><geometry><box size="0.34 0.02 0.015"/></geometry><material name="body"/></visual>
    <visual><origin xyz="0.1202 0.1202 0.02"/><geometry><cylinder radius="0.065" length="0.005"/></geometry><material name="prop"/></visual>
    <visual><origin xyz="-0.1202 0.1202 0.02"/><geometry><cylinder radius="0.065" length="0.005"/></geometry><material name="prop"/></visual>
    <visual><origin xyz="-0.1202 -0.1202 0.02"/><geometry><cylinder radius="0.065" length="0.005"/></geometry><material name="prop"/></visual>
    <visual><origin xyz="0.1202 -0.1202 0.02"/><geometry><cylinder radius="0.065" length="0.005"/></geometry><material name="prop"/></visual>
    <collision><geometry><box size="0.16 0.10 0.06"/></geometry></collision>
    <collision><origin xyz="0.1202 0.1202 0.02"/><geometry><cylinder radius="0.065" length="0.02"/></geometry></collision>
    <collision><origin xyz="-0.1202 0.1202 0.02"/><geometry><cylinder radius="0.065" length="0.02"/></geometry></collision>
    <collision><origin xyz="-0.1202 -0.1202 0.02"/><geometry><cylinder radius="0.065" length="0.02"/></geometry></collision>
    <collision><origin xyz="0.1202 -0.1202 0.02"/><geometry><cylinder radius="0.065" length="0.02"/></geometry></collision>
  </link>
</robot>
