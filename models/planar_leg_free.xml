<!--
  Planar 3-DoF leg whose base moves in the x-z plane and also pitches freely.

  The base (a 6 kg pelvis block) moves on two slide joints, x and z, and a pitch hinge (unactuated).
  Below it a thigh, a shank and a flat foot hang on three hinges about the world y axis
  (hip, knee, ankle), each driven by a torque motor. All units SI; angles in radians.

  Masses and inertias (uniform solids, inertia stated about each body's CoM):
    base   6.0 kg  pelvis and torso, CoM at the hip axis; inertia of a 0.20 x 0.12 x 0.40 m block
    thigh  1.5 kg  capsule r 0.035, length 0.35 m   (iyy = m l^2 / 12 + m r^2 / 4)
    shank  1.0 kg  capsule r 0.030, length 0.35 m
    foot   0.5 kg  box 0.20 x 0.08 x 0.05 m  (sole from heel x=-0.05 to toe x=+0.15 of the ankle)
  Total 9.0 kg. The knee stops at 0.2 rad short of full extension (as most legged robots
  do): at the straight, singular knee the base's vertical motion is not controllable.
  Motors: hip and knee 80 N m, ankle 40 N m (a small electric leg with gearing);
  rotor armature 0.01 kg m^2 on each hinge.

  Contact frame: site "foot" on the sole directly under the ankle; "heel" and "toe" sites
  mark the support region. The plant substeps at 1 ms with a stiff, well-damped contact
  (solref 0.004 1) and friction 1.0, which keeps a standing foot still to well under a
  millimetre (see tests/test_models.py).
-->
<mujoco model="planar_leg_free">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <joint armature="0.01" damping="0.0"/>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>
    <default class="contact">
      <geom contype="1" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.001"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1.5"/>
    <geom name="floor" class="contact" type="plane" size="3 1 0.1" rgba="0.85 0.85 0.8 1"/>
    <body name="base" pos="0 0 0.66428">
      <joint name="base_x" type="slide" axis="1 0 0" armature="0"/>
      <joint name="base_z" type="slide" axis="0 0 1" armature="0"/>
      <joint name="base_pitch" type="hinge" axis="0 1 0" armature="0"/>
      <inertial pos="0 0 0" mass="6.0" diaginertia="0.0872 0.1000 0.0272"/>
      <geom type="box" size="0.10 0.06 0.05" rgba="0.3 0.4 0.8 1"/>
      <site name="base" pos="0 0 0" size="0.01"/>
      <body name="thigh" pos="0 0 0">
        <joint name="hip" type="hinge" axis="0 1 0" range="-2.0 1.2"/>
        <inertial pos="0 0 -0.175" mass="1.5" diaginertia="0.01577 0.01577 0.00092"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.035"/>
        <body name="shank" pos="0 0 -0.35">
          <joint name="knee" type="hinge" axis="0 1 0" range="0.2 2.6"/>
          <inertial pos="0 0 -0.175" mass="1.0" diaginertia="0.01043 0.01043 0.00045"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.03"/>
          <body name="foot" pos="0 0 -0.35">
            <joint name="ankle" type="hinge" axis="0 1 0" range="-1.0 1.0"/>
            <inertial pos="0.05 0 -0.025" mass="0.5" diaginertia="0.00037 0.00177 0.00193"/>
            <geom name="sole" class="contact" type="box" pos="0.05 0 -0.025" size="0.10 0.04 0.025"
                  rgba="0.2 0.2 0.2 1"/>
            <site name="foot" pos="0 0 -0.05" size="0.01"/>
            <site name="heel" pos="-0.05 0 -0.05" size="0.008"/>
            <site name="toe" pos="0.15 0 -0.05" size="0.008"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="hip" joint="hip" ctrlrange="-80 80"/>
    <motor name="knee" joint="knee" ctrlrange="-80 80"/>
    <motor name="ankle" joint="ankle" ctrlrange="-40 40"/>
  </actuator>

  <keyframe>
    <key name="stance" qpos="0 0 0 -0.5 1.0 -0.5"/>
  </keyframe>
</mujoco>
