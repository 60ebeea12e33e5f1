<!-- A torque-limited pendulum: one hinge about y, a point-ish mass at the tip.
     qpos = 0 hangs straight down; qpos = pi is upright. The motor's peak
     torque (2 N m) is below the gravity torque of the horizontal pole
     (m g l = 4.9 N m), so the pendulum has to swing to get up. -->
<mujoco model="pendulum">
  <option timestep="0.01" integrator="RK4"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1"/>
    <geom name="floor" type="plane" pos="0 0 -0.8" size="2 2 0.1" rgba="0.35 0.4 0.45 1"/>
    <geom name="mount" type="box" pos="0 0.05 0" size="0.05 0.02 0.05" rgba="0.3 0.3 0.3 1"/>
    <body name="pole" pos="0 0 0">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.05"/>
      <geom name="pole" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.02" mass="0.1"
            rgba="0.8 0.6 0.2 1"/>
      <geom name="mass" type="sphere" pos="0 0 -0.5" size="0.06" mass="1" rgba="0.8 0.2 0.2 1"/>
      <site name="tip" pos="0 0 -0.5" size="0.01"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="hinge" gear="2" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
  <sensor>
    <framepos name="tip_pos" objtype="site" objname="tip"/>
    <jointpos name="angle" joint="hinge"/>
    <jointvel name="angular_velocity" joint="hinge"/>
  </sensor>
</mujoco>
