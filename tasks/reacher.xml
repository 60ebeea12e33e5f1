<!-- Two-link reacher: a planar arm on the table (hinges about z, so gravity
     does no work), links of 0.1 m and 0.11 m along each body's x axis. The
     target is a body on two force-free slide joints (target_x, target_y);
     its position is in qpos, set at reset, and never changes. -->
<mujoco model="reacher">
  <option timestep="0.01" integrator="RK4"/>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="floor" type="plane" pos="0 0 -0.02" size="0.3 0.3 0.1" rgba="0.35 0.4 0.45 1"/>
    <geom name="root" type="cylinder" size="0.015 0.01" rgba="0.3 0.3 0.3 1"/>
    <body name="link1" pos="0 0 0.01">
      <joint name="shoulder" type="hinge" axis="0 0 1" damping="0.01"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" mass="0.1"
            rgba="0.8 0.6 0.2 1"/>
      <body name="link2" pos="0.1 0 0">
        <!-- joint ranges are in degrees (the MJCF default angle unit) -->
        <joint name="elbow" type="hinge" axis="0 0 1" damping="0.01" limited="true"
               range="-160 160"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0.11 0 0" size="0.01" mass="0.1"
              rgba="0.2 0.4 0.8 1"/>
        <site name="fingertip" pos="0.11 0 0" size="0.012"/>
      </body>
    </body>
    <body name="target" pos="0 0 0.01">
      <joint name="target_x" type="slide" axis="1 0 0"/>
      <joint name="target_y" type="slide" axis="0 1 0"/>
      <geom name="target" type="sphere" size="0.012" mass="0.01" rgba="0.2 0.8 0.2 0.6"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="0.05" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="elbow" joint="elbow" gear="0.05" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
  <sensor>
    <framepos name="fingertip_pos" objtype="site" objname="fingertip"/>
  </sensor>
</mujoco>
