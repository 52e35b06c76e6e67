<?xml version="1.0"?>
<!DOCTYPE mujoco [
  <!ENTITY secret SYSTEM "file:///etc/hostname">
]>
<mujoco model="&secret;">
  <worldbody>
    <body name="l1">
      <joint name="j1" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
      <site name="arm_tip" pos="0.1 0 0"/>
    </body>
  </worldbody>
</mujoco>
