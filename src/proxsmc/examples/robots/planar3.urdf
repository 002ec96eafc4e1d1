<?xml version="1.0"?>
<!-- A planar three-link arm in the x-y plane (joint axes along z), written for proxsmc's
     examples: links of 0.4, 0.35 and 0.25 m, 1.5, 1.0 and 0.5 kg, uniform rods (centre of
     mass at mid-link, I = m l^2 / 12 about it). With gravity along -y (the scenario's
     [plant] gravity = [0.0, -9.81, 0.0]) it is a vertical arm like arm2 with a wrist. -->
<robot name="planar3">
  <link name="base"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="40" velocity="10"/>
  </joint>
  <link name="upper">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper"/>
    <child link="fore"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="20" velocity="10"/>
  </joint>
  <link name="fore">
    <inertial>
      <origin xyz="0.175 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.010208333333333333" ixy="0" ixz="0" iyy="0.010208333333333333" iyz="0" izz="0.010208333333333333"/>
    </inertial>
  </link>
  <joint name="wrist" type="revolute">
    <parent link="fore"/>
    <child link="hand"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="10" velocity="10"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="0.125 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0026041666666666665" ixy="0" ixz="0" iyy="0.0026041666666666665" iyz="0" izz="0.0026041666666666665"/>
    </inertial>
  </link>
</robot>
