<?xml version="1.0"?>
<!-- A 5-joint arm written by hand in common ROS style: a world link with a fixed joint to a
     rotated mount, rpy origins, rotated inertia frames with products of inertia, effort limits
     with transmissions, a passive continuous wrist, a massless camera frame. -->
<robot name="bench_arm">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>

  <link name="world"/>
  <joint name="mount" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0.2 0.1 0.75" rpy="0 0 1.5707963267948966"/>
  </joint>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 -0.05"/>
      <mass value="4.0"/>
      <inertia ixx="0.02" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><geometry><box size="0.2 0.2 0.1"/></geometry><material name="grey"/></visual>
  </link>

  <link name="turret">
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0.3"/>
      <mass value="1.2"/>
      <inertia ixx="0.004" iyy="0.005" izz="0.003" ixy="0.0002" ixz="0.0001" iyz="-0.0003"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.06"/>
      <geometry><cylinder radius="0.05" length="0.12"/></geometry>
    </collision>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base_link"/>
    <child link="turret"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="80" velocity="2.0"/>
    <dynamics damping="2.0" friction="0.5"/>
  </joint>

  <link name="upper">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0.1 -0.2 0.05"/>
      <mass value="2.0"/>
      <inertia ixx="0.002" iyy="0.03" izz="0.031" ixy="0.0004" ixz="-0.0002" iyz="0.0001"/>
    </inertial>
    <collision>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.4"/></geometry>
    </collision>
  </link>
  <joint name="j2" type="revolute">
    <parent link="turret"/>
    <child link="upper"/>
    <origin xyz="0 0 0.12" rpy="0 -0.4 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9" upper="1.9" effort="120" velocity="2.0"/>
    <dynamics damping="3.0"/>
  </joint>

  <link name="fore">
    <inertial>
      <origin xyz="0.15 0 0"/>
      <mass value="1.1"/>
      <inertia ixx="0.001" iyy="0.009" izz="0.0095" ixy="0" ixz="0.0002" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.3"/></geometry>
    </collision>
  </link>
  <joint name="j3" type="revolute">
    <parent link="upper"/>
    <child link="fore"/>
    <origin xyz="0.4 0 0" rpy="0 0.9 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="0.3" effort="60" velocity="3.0"/>
    <dynamics damping="1.5" friction="0.2"/>
  </joint>

  <link name="wrist">
    <inertial>
      <origin xyz="0.04 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0003" iyy="0.0004" izz="0.0004" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.04 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="0.08"/></geometry>
    </collision>
  </link>
  <joint name="j4" type="revolute">
    <parent link="fore"/>
    <child link="wrist"/>
    <origin xyz="0.3 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-1.5" upper="1.5" effort="20" velocity="4.0"/>
  </joint>

  <link name="flange">
    <inertial>
      <origin xyz="0.02 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0001" iyy="0.0001" izz="0.0001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.02 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="j5" type="continuous">
    <parent link="wrist"/>
    <child link="flange"/>
    <origin xyz="0.08 0 0"/>
    <axis xyz="1 0 0"/>
    <dynamics damping="0.1"/>
  </joint>

  <link name="tool_tip"/>
  <joint name="tool_fixed" type="fixed">
    <parent link="flange"/>
    <child link="tool_tip"/>
    <origin xyz="0.07 0 0" rpy="0 0 0.5"/>
  </joint>

  <link name="camera"/>
  <joint name="camera_mount" type="fixed">
    <parent link="fore"/>
    <child link="camera"/>
    <origin xyz="0.1 0 0.05" rpy="0 0.3 0"/>
  </joint>

  <transmission name="t1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="j1"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="m1"><mechanicalReduction>100</mechanicalReduction></actuator>
  </transmission>
  <transmission name="t2">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="j2"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="m2"><mechanicalReduction>80</mechanicalReduction></actuator>
  </transmission>
</robot>
