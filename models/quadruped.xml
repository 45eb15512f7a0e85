<!--
  A 12-DoF quadruped: a trunk on a free joint and four legs of hip abduction, hip and knee.

  Sized as a small electric quadruped (about the Unitree Go1's proportions). The trunk moves
  freely in 3D (a free joint: position and a unit quaternion, 7 coordinates, 6 velocities).
  Each leg hangs from a hip body at a trunk corner: hip abduction about the trunk's x axis,
  then hip and knee about the leg's y axis; the foot is a small sphere at the end of the calf.
  All units SI; angles in radians.

  Masses and inertias (uniform solids, inertia about each body's CoM):
    trunk  6.0  kg  box 0.38 x 0.20 x 0.10 m
    hip    0.6  kg  per leg, a short cylinder at the abduction axis
    thigh  1.0  kg  per leg, capsule r 0.02, length 0.213 m (iyy = m l^2 / 12 + m r^2 / 4)
    calf   0.25 kg  per leg, rod 0.2 kg of length 0.213 m plus a 0.05 kg sphere foot, r 0.02
  Total 13.4 kg. Hips at x = +-0.19, y = +-0.05 of the trunk centre; the thigh 0.08 m further
  out, so the feet stand 0.38 m apart along x and 0.26 m across.
  Motors: abduction and hip 23.7 N m, knee 35.5 N m (the Go1's limits); rotor armature
  0.01 kg m^2 on every leg joint.

  Contact frames: a site at the centre of each foot sphere ("foot_FL", "foot_RL", "foot_RR",
  "foot_FR"); the controller holds each still (3 rows: a point foot). The plant substeps at
  1 ms with the legs' stiff, well-damped contact (solref 0.004 1), friction 0.8 and an
  elliptic cone. The stance keyframe puts the hips at 0.8 rad and the knees at -1.6 rad, each
  foot straight under its hip, the sphere touching the floor.
-->
<mujoco model="quadruped">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <joint armature="0.01" damping="0.0"/>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>
    <default class="contact">
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.001"/>
      <default class="foot">
        <geom type="sphere" pos="0 0 -0.213" size="0.02" rgba="0.2 0.2 0.2 1"/>
      </default>
    </default>
    <default class="abduction">
      <joint axis="1 0 0" range="-0.8 0.8"/>
    </default>
    <default class="hip">
      <joint axis="0 1 0" range="-1.0 3.0"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" range="-2.7 -0.9"/>
    </default>
    <default class="thigh">
      <geom type="capsule" fromto="0 0 0 0 0 -0.213" size="0.02"/>
    </default>
    <default class="calf">
      <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.012"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1.5"/>
    <geom name="floor" class="contact" type="plane" size="4 4 0.1" rgba="0.85 0.85 0.8 1"/>
    <body name="trunk" pos="0 0 0.3168">
      <freejoint name="trunk"/>
      <inertial pos="0 0 0" mass="6.0" diaginertia="0.025 0.0772 0.0922"/>
      <geom type="box" size="0.19 0.10 0.05" rgba="0.3 0.4 0.8 1"/>
      <site name="trunk" pos="0 0 0" size="0.01"/>

      <body name="FL_hip" pos="0.19 0.05 0">
        <joint name="FL_abduction" class="abduction"/>
        <inertial pos="0 0.04 0" mass="0.6" diaginertia="0.0004 0.0004 0.0004"/>
        <geom type="cylinder" fromto="0 0 0 0 0.08 0" size="0.03"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <joint name="FL_hip" class="hip"/>
          <inertial pos="0 0 -0.1065" mass="1.0" diaginertia="0.00388 0.00388 0.0002"/>
          <geom class="thigh"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <joint name="FL_knee" class="knee"/>
            <inertial pos="0 0 -0.1278" mass="0.25" diaginertia="0.001225 0.001225 0.000022"/>
            <geom class="calf"/>
            <geom name="FL_foot" class="foot"/>
            <site name="foot_FL" pos="0 0 -0.213" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.19 0.05 0">
        <joint name="RL_abduction" class="abduction"/>
        <inertial pos="0 0.04 0" mass="0.6" diaginertia="0.0004 0.0004 0.0004"/>
        <geom type="cylinder" fromto="0 0 0 0 0.08 0" size="0.03"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <joint name="RL_hip" class="hip"/>
          <inertial pos="0 0 -0.1065" mass="1.0" diaginertia="0.00388 0.00388 0.0002"/>
          <geom class="thigh"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <joint name="RL_knee" class="knee"/>
            <inertial pos="0 0 -0.1278" mass="0.25" diaginertia="0.001225 0.001225 0.000022"/>
            <geom class="calf"/>
            <geom name="RL_foot" class="foot"/>
            <site name="foot_RL" pos="0 0 -0.213" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.19 -0.05 0">
        <joint name="RR_abduction" class="abduction"/>
        <inertial pos="0 -0.04 0" mass="0.6" diaginertia="0.0004 0.0004 0.0004"/>
        <geom type="cylinder" fromto="0 0 0 0 -0.08 0" size="0.03"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <joint name="RR_hip" class="hip"/>
          <inertial pos="0 0 -0.1065" mass="1.0" diaginertia="0.00388 0.00388 0.0002"/>
          <geom class="thigh"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <joint name="RR_knee" class="knee"/>
            <inertial pos="0 0 -0.1278" mass="0.25" diaginertia="0.001225 0.001225 0.000022"/>
            <geom class="calf"/>
            <geom name="RR_foot" class="foot"/>
            <site name="foot_RR" pos="0 0 -0.213" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="FR_hip" pos="0.19 -0.05 0">
        <joint name="FR_abduction" class="abduction"/>
        <inertial pos="0 -0.04 0" mass="0.6" diaginertia="0.0004 0.0004 0.0004"/>
        <geom type="cylinder" fromto="0 0 0 0 -0.08 0" size="0.03"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <joint name="FR_hip" class="hip"/>
          <inertial pos="0 0 -0.1065" mass="1.0" diaginertia="0.00388 0.00388 0.0002"/>
          <geom class="thigh"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <joint name="FR_knee" class="knee"/>
            <inertial pos="0 0 -0.1278" mass="0.25" diaginertia="0.001225 0.001225 0.000022"/>
            <geom class="calf"/>
            <geom name="FR_foot" class="foot"/>
            <site name="foot_FR" pos="0 0 -0.213" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FL_abduction" joint="FL_abduction" ctrlrange="-23.7 23.7"/>
    <motor name="FL_hip" joint="FL_hip" ctrlrange="-23.7 23.7"/>
    <motor name="FL_knee" joint="FL_knee" ctrlrange="-35.5 35.5"/>
    <motor name="RL_abduction" joint="RL_abduction" ctrlrange="-23.7 23.7"/>
    <motor name="RL_hip" joint="RL_hip" ctrlrange="-23.7 23.7"/>
    <motor name="RL_knee" joint="RL_knee" ctrlrange="-35.5 35.5"/>
    <motor name="RR_abduction" joint="RR_abduction" ctrlrange="-23.7 23.7"/>
    <motor name="RR_hip" joint="RR_hip" ctrlrange="-23.7 23.7"/>
    <motor name="RR_knee" joint="RR_knee" ctrlrange="-35.5 35.5"/>
    <motor name="FR_abduction" joint="FR_abduction" ctrlrange="-23.7 23.7"/>
    <motor name="FR_hip" joint="FR_hip" ctrlrange="-23.7 23.7"/>
    <motor name="FR_knee" joint="FR_knee" ctrlrange="-35.5 35.5"/>
  </actuator>

  <keyframe>
    <key name="stance" qpos="0 0 0.3168 1 0 0 0  0 0.8 -1.6  0 0.8 -1.6  0 0.8 -1.6  0 0.8 -1.6"/>
  </keyframe>
</mujoco>
