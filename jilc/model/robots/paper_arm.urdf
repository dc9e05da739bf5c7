<?xml version='1.0' encoding='ASCII'?>
<robot name="paper_arm">
  <link name="base_link"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.0 0.0 0.075" rpy="0.0 -0.0 0.0"/>
      <mass value="0.15"/>
      <inertia ixx="0.00029624999999999996" ixy="0.0" ixz="0.0" iyy="0.00029624999999999996" iyz="0.0" izz="3e-05"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.0 0.0 0.25" rpy="0.0 -0.0 0.0"/>
      <mass value="0.5"/>
      <inertia ixx="0.010466666666666666" ixy="0.0" ixz="0.0" iyy="0.010466666666666666" iyz="0.0" izz="0.0001"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.0 0.175 0.0" rpy="0.0 -0.0 0.0"/>
      <mass value="0.35"/>
      <inertia ixx="0.003607916666666666" ixy="0.0" ixz="0.0" iyy="7e-05" iyz="0.0" izz="0.003607916666666666"/>
    </inertial>
  </link>
  <link name="tip"/>
  <joint name="joint1" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="0.0 0.0 1.0"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.0 0.0 0.15" rpy="0.0 -0.0 0.0"/>
    <axis xyz="-1.0 0.0 0.0"/>
  </joint>
  <joint name="joint3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.0 0.0 0.5" rpy="0.0 -0.0 0.0"/>
    <axis xyz="-1.0 0.0 0.0"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link3"/>
    <child link="tip"/>
    <origin xyz="0.0 0.35 0.0" rpy="0.0 -0.0 0.0"/>
  </joint>
</robot>
