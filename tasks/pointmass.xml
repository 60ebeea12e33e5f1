<!-- Point mass: a 0.3 kg puck on two slide joints (x, y) in a 0.6 m square,
     pushed by two motors of at most 1 N. The target is a body on two
     frictionless, force-free slide joints (target_x, target_y): its position
     is part of qpos, set at reset, and never changes (zero velocity, no force). -->
<mujoco model="pointmass">
  <option timestep="0.01" integrator="RK4"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <joint type="slide"/>
  </default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="floor" type="plane" pos="0 0 -0.02" size="0.4 0.4 0.1" rgba="0.35 0.4 0.45 1"/>
    <body name="point" pos="0 0 0.01">
      <joint name="x" axis="1 0 0" limited="true" range="-0.3 0.3" damping="0.5"/>
      <joint name="y" axis="0 1 0" limited="true" range="-0.3 0.3" damping="0.5"/>
      <geom name="point" type="sphere" size="0.02" mass="0.3" rgba="0.8 0.2 0.2 1"/>
    </body>
    <body name="target" pos="0 0 0">
      <joint name="target_x" axis="1 0 0"/>
      <joint name="target_y" axis="0 1 0"/>
      <geom name="target" type="cylinder" size="0.025 0.002" mass="0.01" rgba="0.2 0.8 0.2 0.6"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="push_x" joint="x" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="push_y" joint="y" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
