<!--
  Planar biped: two 3-DoF legs under one free-pitch base, in the x-z plane.

  The base (a 6 kg pelvis block) moves on two slide joints, x and z, and a pitch hinge (unactuated).
  From its centre hang two legs, each a thigh, a shank and a flat foot on three hinges about the
  world y axis (hip, knee, ankle), each driven by a torque motor; each leg is the free-pitch
  leg's (planar_leg_free.xml). The legs sit 0.2 m apart along y for the picture only: every
  joint turns about y, so the model is planar, and the legs do not collide with each other
  (the soles touch the floor only: contype 1 / conaffinity 2 against the floor's 2 / 1).
  All units SI; angles in radians.

  Masses and inertias (uniform solids, inertia stated about each body's CoM):
    base   6.0 kg  pelvis and torso, CoM at the hip axis; inertia of a 0.20 x 0.12 x 0.40 m block
    thigh  1.5 kg  capsule r 0.035, length 0.35 m   (each leg)
    shank  1.0 kg  capsule r 0.030, length 0.35 m
    foot   0.5 kg  box 0.20 x 0.08 x 0.05 m  (sole from heel x=-0.05 to toe x=+0.15 of the ankle)
  Total 12.0 kg. Knees stop 0.2 rad short of full extension. Motors: hips and knees 80 N m,
  ankles 40 N m; rotor armature 0.01 kg m^2 on each hinge.

  Stance: the feet staggered, the left ankle 0.13 m behind the hip and the right 0.03 m ahead,
  so the two soles span x = -0.18 .. +0.18 m about the hip, each 0.2 m long, 0.16 m apart
  between their middles; both flat, the base 0.664 m up with its pitch 0.

  Contact frames: sites "foot_l" and "foot_r" on each sole directly under its ankle; "heel_*"
  and "toe_*" mark each sole's ends. The plant substeps at 1 ms with the legs' contact.
-->
<mujoco model="planar_biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <joint armature="0.01" damping="0.0"/>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>
    <default class="contact">
      <geom contype="1" conaffinity="2" condim="3" friction="1.0 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.001"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1.5"/>
    <geom name="floor" class="contact" contype="2" conaffinity="1" type="plane" size="3 1 0.1"
          rgba="0.85 0.85 0.8 1"/>
    <body name="base" pos="0 0 0.664">
      <joint name="base_x" type="slide" axis="1 0 0" armature="0"/>
      <joint name="base_z" type="slide" axis="0 0 1" armature="0"/>
      <joint name="base_pitch" type="hinge" axis="0 1 0" armature="0"/>
      <inertial pos="0 0 0" mass="6.0" diaginertia="0.0872 0.1000 0.0272"/>
      <geom type="box" size="0.10 0.14 0.05" rgba="0.3 0.4 0.8 1"/>
      <site name="base" pos="0 0 0" size="0.01"/>
      <body name="thigh_l" pos="0 0.1 0">
        <joint name="hip_l" type="hinge" axis="0 1 0" range="-2.0 1.2"/>
        <inertial pos="0 0 -0.175" mass="1.5" diaginertia="0.01577 0.01577 0.00092"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.035"/>
        <body name="shank_l" pos="0 0 -0.35">
          <joint name="knee_l" type="hinge" axis="0 1 0" range="0.2 2.6"/>
          <inertial pos="0 0 -0.175" mass="1.0" diaginertia="0.01043 0.01043 0.00045"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.03"/>
          <body name="foot_l" pos="0 0 -0.35">
            <joint name="ankle_l" type="hinge" axis="0 1 0" range="-1.0 1.0"/>
            <inertial pos="0.05 0 -0.025" mass="0.5" diaginertia="0.00037 0.00177 0.00193"/>
            <geom name="sole_l" class="contact" type="box" pos="0.05 0 -0.025"
                  size="0.10 0.04 0.025" rgba="0.2 0.2 0.2 1"/>
            <site name="foot_l" pos="0 0 -0.05" size="0.01"/>
            <site name="heel_l" pos="-0.05 0 -0.05" size="0.008"/>
            <site name="toe_l" pos="0.15 0 -0.05" size="0.008"/>
          </body>
        </body>
      </body>
      <body name="thigh_r" pos="0 -0.1 0">
        <joint name="hip_r" type="hinge" axis="0 1 0" range="-2.0 1.2"/>
        <inertial pos="0 0 -0.175" mass="1.5" diaginertia="0.01577 0.01577 0.00092"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.035" rgba="0.6 0.6 0.65 1"/>
        <body name="shank_r" pos="0 0 -0.35">
          <joint name="knee_r" type="hinge" axis="0 1 0" range="0.2 2.6"/>
          <inertial pos="0 0 -0.175" mass="1.0" diaginertia="0.01043 0.01043 0.00045"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.03" rgba="0.6 0.6 0.65 1"/>
          <body name="foot_r" pos="0 0 -0.35">
            <joint name="ankle_r" type="hinge" axis="0 1 0" range="-1.0 1.0"/>
            <inertial pos="0.05 0 -0.025" mass="0.5" diaginertia="0.00037 0.00177 0.00193"/>
            <geom name="sole_r" class="contact" type="box" pos="0.05 0 -0.025"
                  size="0.10 0.04 0.025" rgba="0.3 0.2 0.2 1"/>
            <site name="foot_r" pos="0 0 -0.05" size="0.01"/>
            <site name="heel_r" pos="-0.05 0 -0.05" size="0.008"/>
            <site name="toe_r" pos="0.15 0 -0.05" size="0.008"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="hip_l" joint="hip_l" ctrlrange="-80 80"/>
    <motor name="knee_l" joint="knee_l" ctrlrange="-80 80"/>
    <motor name="ankle_l" joint="ankle_l" ctrlrange="-40 40"/>
    <motor name="hip_r" joint="hip_r" ctrlrange="-80 80"/>
    <motor name="knee_r" joint="knee_r" ctrlrange="-80 80"/>
    <motor name="ankle_r" joint="ankle_r" ctrlrange="-40 40"/>
  </actuator>

  <keyframe>
    <key name="stance" qpos="0 0 0 -0.250148038 0.917586247 -0.667438209 -0.547554230 0.997466242 -0.449912012"/>
  </keyframe>
</mujoco>
