<!-- Cart-pole: a cart on a rail (slider x, limited to +-2 m) carrying a pole
     on a hinge. qpos = (x, theta); theta = 0 is upright, theta = pi hangs down. -->
<mujoco model="cartpole">
  <option timestep="0.01" integrator="RK4"/>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light pos="0 -4 4" dir="0 1 -1"/>
    <geom name="floor" type="plane" pos="0 0 -1.2" size="4 2 0.1" rgba="0.35 0.4 0.45 1"/>
    <geom name="rail" type="capsule" fromto="-2.2 0 0 2.2 0 0" size="0.02" rgba="0.5 0.5 0.5 1"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" limited="true" range="-2 2" damping="0.05"/>
      <geom name="cart" type="box" size="0.2 0.12 0.08" mass="1" rgba="0.2 0.4 0.8 1"/>
      <body name="pole" pos="0 -0.15 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="0.01"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 1" size="0.04" mass="0.1"
              rgba="0.8 0.6 0.2 1"/>
        <site name="tip" pos="0 0 1" size="0.01"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slider" gear="10" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
  <sensor>
    <framepos name="tip_pos" objtype="site" objname="tip"/>
    <jointpos name="cart_position" joint="slider"/>
    <jointpos name="pole_angle" joint="hinge"/>
  </sensor>
</mujoco>
