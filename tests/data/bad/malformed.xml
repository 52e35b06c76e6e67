<mujoco model="broken">
  <worldbody>
    <body name="a" pos="0 0 0">
      <joint name="j" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01">
    </body>
  </worldbody>
</mujoco>
