<!-- A three-legged crawler written by hand: a free torso, legs attached with axis-angle
     orientations, inertia from geom densities, a ground plane, Ant-style contact classes. -->
<mujoco model="tripod">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.005" integrator="RK4"/>

  <default>
    <joint limited="true" damping="1" armature="0.5"/>
    <geom condim="3" density="5" friction="1 0.5 0.5" contype="1" conaffinity="0"/>
    <motor ctrllimited="true" ctrlrange="-1 1"/>
    <default class="hip">
      <joint axis="0 0 1" range="-0.5 0.5"/>
      <geom type="capsule" size="0.05"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" range="0.2 1.5"/>
      <geom type="capsule" size="0.04"/>
    </default>
  </default>

  <worldbody>
    <geom name="ground" type="plane" size="20 20 0.1" contype="1" conaffinity="1"/>
    <body name="chassis" pos="0 0 0.6">
      <freejoint name="float"/>
      <geom type="sphere" size="0.2"/>

      <body name="front_hip" pos="0.2 0 0" childclass="hip">
        <joint name="front_hip_joint"/>
        <geom fromto="0 0 0 0.25 0 0"/>
        <body name="front_shin" pos="0.25 0 0" euler="0 0.6 0" childclass="knee">
          <joint name="front_knee"/>
          <geom fromto="0 0 0 0.4 0 0"/>
          <site name="front_tip" pos="0.45 0 0"/>
        </body>
      </body>

      <body name="left_hip" pos="-0.1 0.17320508075688773 0" axisangle="0 0 1 2.0943951023931953"
            childclass="hip">
        <joint name="left_hip_joint"/>
        <geom fromto="0 0 0 0.25 0 0"/>
        <body name="left_shin" pos="0.25 0 0" euler="0 0.6 0" childclass="knee">
          <joint name="left_knee"/>
          <geom fromto="0 0 0 0.4 0 0"/>
          <site name="left_tip" pos="0.4 0 0"/>
        </body>
      </body>

      <body name="right_hip" pos="-0.1 -0.17320508075688773 0"
            axisangle="0 0 1 -2.0943951023931953" childclass="hip">
        <joint name="right_hip_joint"/>
        <geom fromto="0 0 0 0.3 0 0"/>
        <body name="right_shin" pos="0.3 0 0" euler="0 0.6 0" childclass="knee">
          <!-- passive knee, no tip site: the leg ends where its capsule ends -->
          <joint/>
          <geom fromto="0 0 0 0.35 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor joint="front_hip_joint" gear="30"/>
    <motor joint="front_knee" gear="30"/>
    <motor joint="left_hip_joint" gear="30"/>
    <motor joint="left_knee" gear="30"/>
    <motor joint="right_hip_joint" gear="20"/>
  </actuator>
</mujoco>
