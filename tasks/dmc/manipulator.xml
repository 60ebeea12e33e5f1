<!-- dm_control suite/manipulator.py: make_model(use_peg=False, insert=False) with its ./common includes inlined; with the target body on goal joints; the generated XML re-indented; otherwise verbatim. -->
<mujoco model="planar manipulator">
<!-- inlined from dm_control/suite/common/visual.xml -->
  <visual>
    <headlight ambient=".4 .4 .4" diffuse=".8 .8 .8" specular="0.1 0.1 0.1"/>
    <map znear=".01"/>
    <quality shadowsize="2048"/>
  </visual>
<!-- inlined from dm_control/suite/common/skybox.xml -->
  <asset>
      <texture name="skybox" type="skybox" builtin="gradient" rgb1=".4 .6 .8" rgb2="0 0 0"
               width="800" height="800" mark="random" markrgb="1 1 1"/>
  </asset>
<!-- inlined from dm_control/suite/common/materials.xml -->
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4" width="300" height="300" mark="edge" markrgb=".2 .3 .4"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance=".2"/>
    <material name="self" rgba=".7 .5 .3 1"/>
    <material name="self_default" rgba=".7 .5 .3 1"/>
    <material name="self_highlight" rgba="0 .5 .3 1"/>
    <material name="effector" rgba=".7 .4 .2 1"/>
    <material name="effector_default" rgba=".7 .4 .2 1"/>
    <material name="effector_highlight" rgba="0 .5 .3 1"/>
    <material name="decoration" rgba=".3 .5 .7 1"/>
    <material name="eye" rgba="0 .2 1 1"/>
    <material name="target" rgba=".6 .3 .3 1"/>
    <material name="target_default" rgba=".6 .3 .3 1"/>
    <material name="target_highlight" rgba=".6 .3 .3 .4"/>
    <material name="site" rgba=".5 .5 .5 .3"/>
  </asset>
  <asset>
    <texture name="background" builtin="flat" type="2d" mark="random" markrgb="1 1 1" width="800" height="800" rgb1=".2 .3 .4"/>
    <material name="background" texture="background" texrepeat="1 1" texuniform="true"/>
  </asset>
  <visual>
    <map shadowclip=".5"/>
    <quality shadowsize="2048"/>
  </visual>
  <option timestep="0.001" cone="elliptic"/>
  <default>
    <geom friction=".7" solimp="0.9 0.97 0.001" solref=".005 1"/>
    <joint solimplimit="0 0.99 0.01" solreflimit=".005 1"/>
    <general ctrllimited="true"/>
    <tendon width="0.01"/>
    <site size=".003 .003 .003" material="site" group="3"/>
    <default class="arm">
      <geom type="capsule" material="self" density="500"/>
      <joint type="hinge" pos="0 0 0" axis="0 -1 0" limited="true"/>
      <default class="hand">
        <joint damping=".5" range="-10 60"/>
        <geom size=".008"/>
        <site type="box" size=".018 .005 .005" pos=".022 0 -.002" euler="0 15 0" group="4"/>
        <default class="fingertip">
          <geom type="sphere" size=".008" material="effector"/>
          <joint damping=".01" stiffness=".01" range="-40 20"/>
          <site size=".012 .005 .008" pos=".003 0 .003" group="4" euler="0 0 0"/>
        </default>
      </default>
    </default>
    <default class="object">
      <geom material="self"/>
    </default>
    <default class="task">
      <site rgba="0 0 0 0"/>
    </default>
    <default class="obstacle">
      <geom material="decoration" friction="0"/>
    </default>
    <default class="ghost">
      <geom material="target" contype="0" conaffinity="0"/>
    </default>
  </default>
  <worldbody>
    <!-- Arena -->
    <light name="light" directional="true" diffuse=".6 .6 .6" pos="0 0 1" specular=".3 .3 .3"/>
    <geom name="floor" type="plane" pos="0 0 0" size=".4 .2 10" material="grid"/>
    <geom name="wall1" type="plane" pos="-.682843 0 .282843" size=".4 .2 10" material="grid" zaxis="1 0 1"/>
    <geom name="wall2" type="plane" pos=".682843 0 .282843" size=".4 .2 10" material="grid" zaxis="-1 0 1"/>
    <geom name="background" type="plane" pos="0 .2 .5" size="1 .5 10" material="background" zaxis="0 -1 0"/>
    <camera name="fixed" pos="0 -16 .4" xyaxes="1 0 0 0 0 1" fovy="4"/>
    <!-- Arm -->
    <geom name="arm_root" type="cylinder" fromto="0 -.022 .4 0 .022 .4" size=".024" material="decoration" contype="0" conaffinity="0"/>
    <body name="upper_arm" pos="0 0 .4" childclass="arm">
      <joint name="arm_root" damping="2" limited="false"/>
      <geom name="upper_arm" size=".02" fromto="0 0 0 0 0 .18"/>
      <body name="middle_arm" pos="0 0 .18" childclass="arm">
        <joint name="arm_shoulder" damping="1.5" range="-160 160"/>
        <geom name="middle_arm" size=".017" fromto="0 0 0 0 0 .15"/>
        <body name="lower_arm" pos="0 0 .15">
          <joint name="arm_elbow" damping="1" range="-160 160"/>
          <geom name="lower_arm" size=".014" fromto="0 0 0 0 0 .12"/>
          <body name="hand" pos="0 0 .12">
            <joint name="arm_wrist" damping=".5" range="-140 140"/>
            <geom name="hand" size=".011" fromto="0 0 0 0 0 .03"/>
            <geom name="palm1" fromto="0 0 .03  .03 0 .045" class="hand"/>
            <geom name="palm2" fromto="0 0 .03 -.03 0 .045" class="hand"/>
            <site name="grasp" pos="0 0 .065"/>
            <body name="pinch site" pos="0 0 .090">
              <site name="pinch"/>
              <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
              <camera name="hand" pos="0 -.3 0" xyaxes="1 0 0 0 0 1" mode="track"/>
            </body>
            <site name="palm_touch" type="box" group="4" size=".025 .005 .008" pos="0 0 .043"/>
            <body name="thumb" pos=".03 0 .045" euler="0 -90 0" childclass="hand">
              <joint name="thumb"/>
              <geom name="thumb1" fromto="0 0 0 .02 0 -.01" size=".007"/>
              <geom name="thumb2" fromto=".02 0 -.01 .04 0 -.01" size=".007"/>
              <site name="thumb_touch" group="4"/>
              <body name="thumbtip" pos=".05 0 -.01" childclass="fingertip">
                <joint name="thumbtip"/>
                <geom name="thumbtip1" pos="-.003 0 0"/>
                <geom name="thumbtip2" pos=".003 0 0"/>
                <site name="thumbtip_touch" group="4"/>
              </body>
            </body>
            <body name="finger" pos="-.03 0 .045" euler="0 90 180" childclass="hand">
              <joint name="finger"/>
              <geom name="finger1" fromto="0 0 0 .02 0 -.01" size=".007"/>
              <geom name="finger2" fromto=".02 0 -.01 .04 0 -.01" size=".007"/>
              <site name="finger_touch"/>
              <body name="fingertip" pos=".05 0 -.01" childclass="fingertip">
                <joint name="fingertip"/>
                <geom name="fingertip1" pos="-.003 0 0"/>
                <geom name="fingertip2" pos=".003 0 0"/>
                <site name="fingertip_touch"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <!-- props -->
    <body name="ball" pos=".4 0 .4" childclass="object">
      <joint name="ball_x" type="slide" axis="1 0 0" ref=".4"/>
      <joint name="ball_z" type="slide" axis="0 0 1" ref=".4"/>
      <joint name="ball_y" type="hinge" axis="0 1 0"/>
      <geom name="ball" type="sphere" size=".022"/>
      <site name="ball" type="sphere"/>
    </body>
    <!-- receptacles -->
    <!-- targets -->
    <!-- mjrl: the per-episode target on goal joints (see tasks/dmc/mjcf.py) -->
    <body name="target_ball" pos="0 .001 0" childclass="ghost" gravcomp="1">
      <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
      <joint name="target_x" type="slide" axis="1 0 0" damping="0" stiffness="0" armature="0" limited="false"/>
      <joint name="target_z" type="slide" axis="0 0 1" damping="0" stiffness="0" armature="0" limited="false"/>
      <joint name="target_y" type="hinge" axis="0 1 0" damping="0" stiffness="0" armature="0" limited="false"/>
      <geom name="target_ball" type="sphere" size=".02"/>
      <site name="target_ball" type="sphere"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="grasp">
      <joint joint="thumb" coef=".5"/>
      <joint joint="finger" coef=".5"/>
    </fixed>
    <fixed name="coupling">
      <joint joint="thumb" coef="-.5"/>
      <joint joint="finger" coef=".5"/>
    </fixed>
  </tendon>
  <equality>
    <tendon name="coupling" tendon1="coupling" solimp="0.95 0.99 0.001" solref=".005 .5"/>
  </equality>
  <sensor>
    <touch name="palm_touch" site="palm_touch"/>
    <touch name="finger_touch" site="finger_touch"/>
    <touch name="thumb_touch" site="thumb_touch"/>
    <touch name="fingertip_touch" site="fingertip_touch"/>
    <touch name="thumbtip_touch" site="thumbtip_touch"/>
  </sensor>
  <actuator>
    <motor name="root" joint="arm_root" ctrlrange="-1 1" gear="12"/>
    <motor name="shoulder" joint="arm_shoulder" ctrlrange="-1 1" gear="8"/>
    <motor name="elbow" joint="arm_elbow" ctrlrange="-1 1" gear="4"/>
    <motor name="wrist" joint="arm_wrist" ctrlrange="-1 1" gear="2"/>
    <motor name="grasp" tendon="grasp" ctrlrange="-1 1" gear="2"/>
  </actuator>
</mujoco>
