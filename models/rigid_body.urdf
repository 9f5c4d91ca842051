<?xml version="1.0"?>
<!-- A homogeneous box, 0.6 x 0.4 x 0.2 m, 2 kg: inertia about its centre
     Ixx = m (b^2 + c^2) / 12, Iyy = m (a^2 + c^2) / 12, Izz = m (a^2 + b^2) / 12. -->
<robot name="rigid_body">
  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0333333333333" ixy="0" ixz="0" iyy="0.0666666666667" iyz="0" izz="0.0866666666667"/>
    </inertial>
    <visual>
      <geometry><box size="0.6 0.4 0.2"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
  </link>
</robot>
