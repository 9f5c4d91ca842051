<?xml version="1.0"?>
<!-- A unicycle: a wheel of radius 0.2 m rolling along the body x axis (axle along body y),
     on the plane z = 0 (the body frame is the contact point), with a small fork and seat.
     Inertial: m = 1 kg, Izz = 2 kg m^2 about the vertical axis (the paper's m and J). -->
<robot name="unicycle">
  <link name="body">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="2.0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.2" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.2" length="0.06"/></geometry>
      <material name="tyre"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.2" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.12"/></geometry>
      <material name="hub"><color rgba="0.8 0.8 0.8 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.38" rpy="0 0 0"/>
      <geometry><box size="0.04 0.1 0.36"/></geometry>
      <material name="fork"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0.58" rpy="0 0 0"/>
      <geometry><box size="0.22 0.1 0.04"/></geometry>
      <material name="seat"><color rgba="0.9 0.6 0.1 1"/></material>
    </visual>
  </link>
</robot>
