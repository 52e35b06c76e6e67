<!-- A 4-joint arm on a pedestal, written by hand in everyday MJCF style: angles in degrees,
     defaults classes, euler orientations, inertia inferred from geoms, a passive wrist. -->
<mujoco model="pedestal_arm">
  <compiler angle="degree" eulerseq="xyz" autolimits="true"/>
  <option timestep="0.002" integrator="Euler" gravity="0 0 -9.81"/>

  <default>
    <joint type="hinge" damping="0.5" armature="0.01"/>
    <geom type="capsule" size="0.03" density="800" contype="0" conaffinity="0" rgba=".6 .6 .7 1"/>
    <motor ctrlrange="-2 2"/>
    <default class="wrist">
      <joint damping="0.1" frictionloss="0.05"/>
      <geom size="0.02" rgba=".8 .4 .2 1"/>
    </default>
  </default>

  <asset>
    <material name="steel" rgba=".7 .7 .75 1" specular="0.8"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <camera name="side" pos="2 0 1" xyaxes="0 1 0 -0.3 0 1"/>
    <body name="pedestal" pos="0.5 -0.25 0.2">
      <geom type="cylinder" size="0.08 0.1" pos="0 0 -0.1" material="steel"/>
      <body name="upper_yaw" pos="0 0 0.05">
        <!-- no axis: MJCF's default hinge axis is 0 0 1 -->
        <joint name="yaw" range="-170 170"/>
        <geom fromto="0 0 0 0 0 0.3"/>
        <body name="upper_arm" pos="0 0 0.3" euler="0 0 90">
          <joint name="shoulder" axis="0 1 0" range="-90 90"/>
          <geom fromto="0 0 0 0.35 0 0"/>
          <body name="forearm" pos="0.35 0 0">
            <joint name="elbow" axis="0 1 0" range="-150 10"/>
            <geom fromto="0 0 0 0.3 0 0"/>
            <body name="hand" pos="0.3 0 0" euler="90 0 0" childclass="wrist">
              <joint name="wrist" axis="1 0 0" limited="false"/>
              <geom fromto="0 0 0 0.1 0 0"/>
              <site name="fingertip" pos="0.12 0 0" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="yaw_motor" joint="yaw" gear="40"/>
    <motor name="shoulder_motor" joint="shoulder" gear="60" ctrlrange="-1 1"/>
    <general name="elbow_servo" joint="elbow" gainprm="25" gear="2" ctrlrange="-1.5 1"
             ctrllimited="true"/>
  </actuator>

  <sensor>
    <jointpos joint="elbow"/>
  </sensor>
</mujoco>
