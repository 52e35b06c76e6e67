<mujoco model="includer">
  <include file="../arm.xml"/>
</mujoco>
