<?xml version="1.0"?>
<robot name="broken">
  <link name="base"/>
  <link name="l1">
    <inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/>
    <child link="l1"/>
    <origin xyz="0 0 0" rpy="0 0 0"
    <axis xyz="0 0 1"/>
  </joint>
</robot>
