<!--
  Unitree-Go1-class quadruped, written for the Go1Walk task (envs/go1.py) from the robot's published
  dimensions, masses and joint limits, with primitive collision geoms only (no meshes).

  Numbers taken as published (Unitree's go1 URDF / the MuJoCo Menagerie model):
    trunk mass 5.204 kg, COM (0.0223, 0.002, -0.0005), principal inertia (0.0717, 0.0630, 0.0168);
    hip 0.680 kg, thigh 1.009 kg, calf (with foot) 0.195862 kg; total 12.75 kg;
    hip joints at (+-0.1881, +-0.04675, 0); thigh joints 0.08 m outboard of the hip joints;
    thigh and calf lengths 0.213 m; hip range +-0.863 rad, thigh -0.686..4.501 rad,
    calf -2.818..-0.888 rad; torque limits 23.7 N m (hip, thigh) and 35.55 N m (calf);
    rotor armature 0.01 kg m^2, joint friction loss 0.2 N m.
  Approximations (ours):
    link inertias as diagonal tensors in the body frame: the published principal moments, each
    assigned to the body axis its principal axis lies closest to (those axes are within a few
    degrees of the body axes), i.e. the small products of inertia are dropped;
    collision shapes: trunk box 0.3762 x 0.0935 x 0.114 m (the URDF's collision box), hip motor
    cylinders r 0.046, thigh capsule r 0.017, calf capsule r 0.011, foot sphere r 0.023;
    contacts with the floor only (no self-collision), foot friction 0.8, others 0.6.
  Actuation: one affine actuator per joint, a PD controller evaluated at every physics step (its
  velocity term implicit under implicitfast): torque = kp (q0 + 0.5 ctrl - q) - kv qdot with
  kp 50, kv 1, q0 the "home" pose, ctrl in [-1, 1]; the whole torque clipped to the motor's limit
  by forcerange. Physics at 0.004 s.
-->
<mujoco model="go1">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004" integrator="implicitfast"/>

  <default>
    <default class="go1">
      <geom contype="1" conaffinity="0" condim="3" friction="0.6" rgba="0.25 0.25 0.28 1"/>
      <joint axis="0 1 0" damping="0" armature="0.01" frictionloss="0.2"/>
      <general gaintype="fixed" biastype="affine" ctrlrange="-1 1" forcerange="-23.7 23.7"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.863 0.863"/>
      </default>
      <default class="hip">
        <joint range="-0.686 4.501"/>
      </default>
      <default class="knee">
        <joint range="-2.818 -0.888"/>
        <general forcerange="-35.55 35.55"/>
      </default>
      <default class="thigh">
        <geom type="capsule" size="0.017" fromto="-0.01 0 -0.02 -0.01 0 -0.19"/>
      </default>
      <default class="calf">
        <geom type="capsule" size="0.011" fromto="0.01 0 -0.01 0 0 -0.19" rgba="0.4 0.4 0.42 1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.023" pos="0 0 -0.213" friction="0.8 0.02 0.01" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1" condim="3"/>
    <body name="trunk" pos="0 0 0.29" childclass="go1">
      <camera name="track" mode="trackcom" pos="0 -1.2 0.5" xyaxes="1 0 0 0 0.4 1"/>
      <inertial pos="0.0223 0.002 -0.0005" mass="5.204" diaginertia="0.0168101 0.0630105 0.0716565"/>
      <freejoint name="root"/>
      <geom name="trunk" type="box" size="0.1881 0.04675 0.057"/>
      <site name="imu" pos="0 0 0"/>

      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.0049166 0.00762615 -8.865e-05" mass="0.68" diaginertia="0.000398719 0.000734064 0.000468438"/>
        <joint class="abduction" name="FR_hip_joint"/>
        <geom type="cylinder" size="0.046" fromto="0 -0.025 0 0 -0.065 0"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.00304722 0.019315 -0.0305004" mass="1.009" diaginertia="0.00460903 0.00478717 0.000709268"/>
          <joint class="hip" name="FR_thigh_joint"/>
          <geom class="thigh"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" mass="0.195862" diaginertia="0.00148468 0.00149767 3.58427e-05"/>
            <joint class="knee" name="FR_calf_joint"/>
            <geom class="calf"/>
            <geom name="FR_foot" class="foot"/>
            <site name="FR_foot" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.0049166 -0.00762615 -8.865e-05" mass="0.68" diaginertia="0.000398719 0.000734064 0.000468438"/>
        <joint class="abduction" name="FL_hip_joint"/>
        <geom type="cylinder" size="0.046" fromto="0 0.025 0 0 0.065 0"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial pos="-0.00304722 -0.019315 -0.0305004" mass="1.009" diaginertia="0.00460903 0.00478717 0.000709268"/>
          <joint class="hip" name="FL_thigh_joint"/>
          <geom class="thigh"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" mass="0.195862" diaginertia="0.00148468 0.00149767 3.58427e-05"/>
            <joint class="knee" name="FL_calf_joint"/>
            <geom class="calf"/>
            <geom name="FL_foot" class="foot"/>
            <site name="FL_foot" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.0049166 0.00762615 -8.865e-05" mass="0.68" diaginertia="0.000398719 0.000734064 0.000468438"/>
        <joint class="abduction" name="RR_hip_joint"/>
        <geom type="cylinder" size="0.046" fromto="0 -0.025 0 0 -0.065 0"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.00304722 0.019315 -0.0305004" mass="1.009" diaginertia="0.00460903 0.00478717 0.000709268"/>
          <joint class="hip" name="RR_thigh_joint"/>
          <geom class="thigh"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" mass="0.195862" diaginertia="0.00148468 0.00149767 3.58427e-05"/>
            <joint class="knee" name="RR_calf_joint"/>
            <geom class="calf"/>
            <geom name="RR_foot" class="foot"/>
            <site name="RR_foot" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.0049166 -0.00762615 -8.865e-05" mass="0.68" diaginertia="0.000398719 0.000734064 0.000468438"/>
        <joint class="abduction" name="RL_hip_joint"/>
        <geom type="cylinder" size="0.046" fromto="0 0.025 0 0 0.065 0"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial pos="-0.00304722 -0.019315 -0.0305004" mass="1.009" diaginertia="0.00460903 0.00478717 0.000709268"/>
          <joint class="hip" name="RL_thigh_joint"/>
          <geom class="thigh"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" mass="0.195862" diaginertia="0.00148468 0.00149767 3.58427e-05"/>
            <joint class="knee" name="RL_calf_joint"/>
            <geom class="calf"/>
            <geom name="RL_foot" class="foot"/>
            <site name="RL_foot" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- PD on targets q0 + 0.5 * ctrl, ctrl in [-1, 1]: force = kp * (q0 + 0.5 * ctrl - q) - kv * qdot,
         i.e. gainprm = 0.5 * kp, biasprm = (kp * q0, -kp, -kv), with kp 50, kv 1, q0 the "home" pose;
         envs/go1.py rewrites these from its config. forcerange clips the whole PD torque. -->
    <general class="abduction" name="FR_hip" joint="FR_hip_joint" gainprm="25" biasprm="0 -50 -1"/>
    <general class="hip" name="FR_thigh" joint="FR_thigh_joint" gainprm="25" biasprm="45 -50 -1"/>
    <general class="knee" name="FR_calf" joint="FR_calf_joint" gainprm="25" biasprm="-90 -50 -1"/>
    <general class="abduction" name="FL_hip" joint="FL_hip_joint" gainprm="25" biasprm="0 -50 -1"/>
    <general class="hip" name="FL_thigh" joint="FL_thigh_joint" gainprm="25" biasprm="45 -50 -1"/>
    <general class="knee" name="FL_calf" joint="FL_calf_joint" gainprm="25" biasprm="-90 -50 -1"/>
    <general class="abduction" name="RR_hip" joint="RR_hip_joint" gainprm="25" biasprm="0 -50 -1"/>
    <general class="hip" name="RR_thigh" joint="RR_thigh_joint" gainprm="25" biasprm="45 -50 -1"/>
    <general class="knee" name="RR_calf" joint="RR_calf_joint" gainprm="25" biasprm="-90 -50 -1"/>
    <general class="abduction" name="RL_hip" joint="RL_hip_joint" gainprm="25" biasprm="0 -50 -1"/>
    <general class="hip" name="RL_thigh" joint="RL_thigh_joint" gainprm="25" biasprm="45 -50 -1"/>
    <general class="knee" name="RL_calf" joint="RL_calf_joint" gainprm="25" biasprm="-90 -50 -1"/>
  </actuator>

  <sensor>
    <velocimeter name="local_linvel" site="imu"/>
    <gyro name="gyro" site="imu"/>
    <contact name="FR_contact" geom1="FR_foot" geom2="floor" num="1" data="found"/>
    <contact name="FL_contact" geom1="FL_foot" geom2="floor" num="1" data="found"/>
    <contact name="RR_contact" geom1="RR_foot" geom2="floor" num="1" data="found"/>
    <contact name="RL_contact" geom1="RL_foot" geom2="floor" num="1" data="found"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 0.29 1 0 0 0  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8"
      ctrl="0 0 0  0 0 0  0 0 0  0 0 0"/>
  </keyframe>
</mujoco>
