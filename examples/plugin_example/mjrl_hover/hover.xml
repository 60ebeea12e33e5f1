<!-- A 0.5 kg ball on a vertical slide, lifted by a thruster of at most 10 N
     (gravity pulls with 4.9 N). qpos = height z in metres. -->
<mujoco model="hover">
  <option timestep="0.01"/>
  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="1 1 0.1" contype="0" conaffinity="0"/>
    <body name="ball" pos="0 0 0">
      <joint name="z" type="slide" axis="0 0 1" limited="true" range="0 3" damping="0.1"/>
      <geom name="ball" type="sphere" size="0.05" mass="0.5" rgba="0.9 0.5 0.1 1"
            contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="thrust" joint="z" gear="10" ctrlrange="0 1" ctrllimited="true"/>
  </actuator>
</mujoco>
