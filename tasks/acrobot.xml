<!-- Acrobot: two links hanging from a fixed shoulder; only the elbow is driven.
     qpos = (theta1, theta2): theta1 = 0 points the upper arm straight up,
     theta2 is the elbow angle relative to the upper arm. Each link is 1 m
     long and weighs 0.5 kg; the elbow motor's 2 N m is below the gravity
     torque the lower arm can exert (2.45 N m), so it must pump energy. -->
<mujoco model="acrobot">
  <option timestep="0.01" integrator="RK4"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <joint type="hinge" axis="0 1 0" damping="0.05"/>
  </default>
  <worldbody>
    <light pos="0 -6 6" dir="0 1 -1"/>
    <geom name="floor" type="plane" pos="0 0 -0.2" size="3 2 0.1" rgba="0.35 0.4 0.45 1"/>
    <body name="upper_arm" pos="0 0 2.1">
      <joint name="shoulder"/>
      <geom name="upper_arm" type="capsule" fromto="0 0 0 0 0 1" size="0.04" mass="0.5"
            rgba="0.8 0.6 0.2 1"/>
      <body name="lower_arm" pos="0 0 1">
        <joint name="elbow"/>
        <geom name="lower_arm" type="capsule" fromto="0 0 0 0 0 1" size="0.04" mass="0.5"
              rgba="0.2 0.4 0.8 1"/>
        <site name="tip" pos="0 0 1" size="0.02"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="elbow" joint="elbow" gear="2" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
  <sensor>
    <framepos name="tip_pos" objtype="site" objname="tip"/>
  </sensor>
</mujoco>
