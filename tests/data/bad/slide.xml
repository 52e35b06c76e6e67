<mujoco model="slider">
  <worldbody>
    <body name="base">
      <body name="carriage">
        <joint name="rail" type="slide" axis="1 0 0"/>
        <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
      </body>
    </body>
  </worldbody>
</mujoco>
