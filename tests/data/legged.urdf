<?xml version="1.0"?>
<!-- A quadruped written by hand: the chassis floats (a world link with a floating joint),
     limited revolute hips about z, knees about y; inertia given with
     rotated frames; feet as fixed end links. -->
<robot name="walker">
  <link name="world"/>
  <joint name="root" type="floating">
    <parent link="world"/>
    <child link="chassis"/>
    <origin xyz="0 0 0.55"/>
  </joint>
  <link name="chassis">
    <inertial>
      <mass value="5.0"/>
      <inertia ixx="0.05" iyy="0.06" izz="0.08" ixy="0.001" ixz="0" iyz="0"/>
    </inertial>
    <collision><geometry><sphere radius="0.2"/></geometry></collision>
  </link>
  <link name="fl_thigh">
    <inertial>
      <origin xyz="0.11 0 0" rpy="0.2 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0004" iyy="0.003" izz="0.0031" ixy="0" ixz="0.00005" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.11 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.22"/></geometry>
    </collision>
  </link>
  <joint name="fl_hip" type="revolute">
    <parent link="chassis"/>
    <child link="fl_thigh"/>
    <origin xyz="0.12727922061357855 0.12727922061357855 0" rpy="0 0 0.7853981633974483"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" effort="25" velocity="8"/>
    <dynamics damping="0.8" friction="0.05"/>
  </joint>
  <link name="fl_shin">
    <inertial>
      <origin xyz="0.175 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0002" iyy="0.0035" izz="0.0035" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.175 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="0.35"/></geometry>
    </collision>
  </link>
  <joint name="fl_knee" type="revolute">
    <parent link="fl_thigh"/>
    <child link="fl_shin"/>
    <origin xyz="0.22 0 0" rpy="0 0.8 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.1" upper="1.7" effort="18" velocity="8"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="fl_tip"/>
  <joint name="fl_ankle" type="fixed">
    <parent link="fl_shin"/>
    <child link="fl_tip"/>
    <origin xyz="0.37 0 0"/>
  </joint>
  <link name="rl_thigh">
    <inertial>
      <origin xyz="0.115 0 0" rpy="0.2 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0004" iyy="0.003" izz="0.0031" ixy="0" ixz="0.00005" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.115 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.23"/></geometry>
    </collision>
  </link>
  <joint name="rl_hip" type="revolute">
    <parent link="chassis"/>
    <child link="rl_thigh"/>
    <origin xyz="-0.12727922061357855 0.12727922061357855 0" rpy="0 0 2.356194490192345"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" effort="25" velocity="8"/>
    <dynamics damping="0.8" friction="0.05"/>
  </joint>
  <link name="rl_shin">
    <inertial>
      <origin xyz="0.17 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0002" iyy="0.0035" izz="0.0035" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.17 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="0.34"/></geometry>
    </collision>
  </link>
  <joint name="rl_knee" type="revolute">
    <parent link="rl_thigh"/>
    <child link="rl_shin"/>
    <origin xyz="0.23 0 0" rpy="0 0.8 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.1" upper="1.7" effort="18" velocity="8"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="rl_tip"/>
  <joint name="rl_ankle" type="fixed">
    <parent link="rl_shin"/>
    <child link="rl_tip"/>
    <origin xyz="0.36 0 0"/>
  </joint>
  <link name="rr_thigh">
    <inertial>
      <origin xyz="0.12 0 0" rpy="0.2 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0004" iyy="0.003" izz="0.0031" ixy="0" ixz="0.00005" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.12 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.24"/></geometry>
    </collision>
  </link>
  <joint name="rr_hip" type="revolute">
    <parent link="chassis"/>
    <child link="rr_thigh"/>
    <origin xyz="-0.12727922061357858 -0.12727922061357855 0" rpy="0 0 -2.356194490192345"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" effort="25" velocity="8"/>
    <dynamics damping="0.8" friction="0.05"/>
  </joint>
  <link name="rr_shin">
    <inertial>
      <origin xyz="0.165 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0002" iyy="0.0035" izz="0.0035" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.165 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="0.33"/></geometry>
    </collision>
  </link>
  <joint name="rr_knee" type="revolute">
    <parent link="rr_thigh"/>
    <child link="rr_shin"/>
    <origin xyz="0.24 0 0" rpy="0 0.8 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.1" upper="1.7" effort="18" velocity="8"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="rr_foot"/>
  <joint name="rr_ankle" type="fixed">
    <parent link="rr_shin"/>
    <child link="rr_foot"/>
    <origin xyz="0.35 0 0"/>
  </joint>
  <link name="fr_thigh">
    <inertial>
      <origin xyz="0.125 0 0" rpy="0.2 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0004" iyy="0.003" izz="0.0031" ixy="0" ixz="0.00005" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.25"/></geometry>
    </collision>
  </link>
  <joint name="fr_hip" type="revolute">
    <parent link="chassis"/>
    <child link="fr_thigh"/>
    <origin xyz="0.12727922061357852 -0.12727922061357858 0" rpy="0 0 -0.7853981633974483"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" effort="25" velocity="8"/>
    <dynamics damping="0.8" friction="0.05"/>
  </joint>
  <link name="fr_shin">
    <inertial>
      <origin xyz="0.16 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0002" iyy="0.0035" izz="0.0035" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.16 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="0.32"/></geometry>
    </collision>
  </link>
  <joint name="fr_knee" type="revolute">
    <parent link="fr_thigh"/>
    <child link="fr_shin"/>
    <origin xyz="0.25 0 0" rpy="0 0.8 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.1" upper="1.7" effort="18" velocity="8"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="fr_foot"/>
  <joint name="fr_ankle" type="fixed">
    <parent link="fr_shin"/>
    <child link="fr_foot"/>
    <origin xyz="0.34 0 0"/>
  </joint>
</robot>
