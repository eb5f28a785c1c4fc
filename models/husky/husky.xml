<!-- A Husky-v.2-like quadruped (Northeastern University), for imfloco.
     Every number is listed with its source or marked assumed in README.md beside this file.
     Leg order FL, FR, RL, RR; per leg hip_abduction (x), hip_pitch (y), knee (y) actuated by
     Dynamixel XH540-W270-class position servos, and one passive spring-damper pitch joint. -->
<mujoco model="husky_v2">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast"/>

  <default>
    <default class="husky">
      <geom contype="1" conaffinity="0" condim="3" friction="1.0 0.005 0.0001" rgba="0.25 0.27 0.3 1"/>
      <!-- XH540-W270: armature = rotor inertia 4.0e-7 kg m^2 x gear ratio 272.5^2 (README.md) -->
      <joint type="hinge" armature="0.0297" damping="0.05" frictionloss="0.0"/>
      <position kp="20" kv="0.5" forcerange="-10.6 10.6"/>
      <default class="passive">
        <joint axis="0 1 0" armature="0" stiffness="3" damping="0.05" range="-0.35 0.35"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.02" friction="1.0 0.005 0.0001" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.36" childclass="husky">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="3.6" diaginertia="0.01272 0.06108 0.0678"/>
      <geom name="base" type="box" size="0.22 0.09 0.05"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <body name="FL_hip" pos="0.18 0.07 0">
        <joint name="FL_hip_abduction" axis="1 0 0" range="-0.6 0.6"/>
        <inertial pos="0 0.02 0" mass="0.2" diaginertia="1e-4 1e-4 1e-4"/>
        <geom type="cylinder" size="0.025 0.02" quat="0.7071068 0.7071068 0 0" pos="0 0.02 0"/>
        <body name="FL_thigh" pos="0 0.045 0">
          <joint name="FL_hip_pitch" axis="0 1 0" range="-1.5 2.5"/>
          <inertial pos="0 0 -0.05" mass="0.25" diaginertia="6e-4 6e-4 1e-4"/>
          <geom type="capsule" size="0.015" fromto="0 0 0 0 0 -0.2"/>
          <body name="FL_calf" pos="0 0 -0.2">
            <joint name="FL_knee" axis="0 1 0" range="-2.6 -0.3"/>
            <inertial pos="0 0 -0.02" mass="0.225" diaginertia="4e-4 4e-4 2e-4"/>
            <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.09"/>
            <body name="FL_toe" pos="0 0 -0.09" euler="0 0.6 0">
              <joint name="FL_passive" class="passive"/>
              <inertial pos="0 0 -0.05" mass="0.1" diaginertia="5e-5 5e-5 1e-5"/>
              <geom type="capsule" size="0.01" fromto="0 0 0 0 0 -0.08"/>
              <geom name="FL_foot" class="foot" pos="0 0 -0.08"/>
              <site name="FL_foot" pos="0 0 -0.1" size="0.005"/>
              <site name="FL_foot_touch" pos="0 0 -0.08" size="0.025"/>
            </body>
          </body>
        </body>
      </body>
      <body name="FR_hip" pos="0.18 -0.07 0">
        <joint name="FR_hip_abduction" axis="1 0 0" range="-0.6 0.6"/>
        <inertial pos="0 -0.02 0" mass="0.2" diaginertia="1e-4 1e-4 1e-4"/>
        <geom type="cylinder" size="0.025 0.02" quat="0.7071068 0.7071068 0 0" pos="0 -0.02 0"/>
        <body name="FR_thigh" pos="0 -0.045 0">
          <joint name="FR_hip_pitch" axis="0 1 0" range="-1.5 2.5"/>
          <inertial pos="0 0 -0.05" mass="0.25" diaginertia="6e-4 6e-4 1e-4"/>
          <geom type="capsule" size="0.015" fromto="0 0 0 0 0 -0.2"/>
          <body name="FR_calf" pos="0 0 -0.2">
            <joint name="FR_knee" axis="0 1 0" range="-2.6 -0.3"/>
            <inertial pos="0 0 -0.02" mass="0.225" diaginertia="4e-4 4e-4 2e-4"/>
            <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.09"/>
            <body name="FR_toe" pos="0 0 -0.09" euler="0 0.6 0">
              <joint name="FR_passive" class="passive"/>
              <inertial pos="0 0 -0.05" mass="0.1" diaginertia="5e-5 5e-5 1e-5"/>
              <geom type="capsule" size="0.01" fromto="0 0 0 0 0 -0.08"/>
              <geom name="FR_foot" class="foot" pos="0 0 -0.08"/>
              <site name="FR_foot" pos="0 0 -0.1" size="0.005"/>
              <site name="FR_foot_touch" pos="0 0 -0.08" size="0.025"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.18 0.07 0">
        <joint name="RL_hip_abduction" axis="1 0 0" range="-0.6 0.6"/>
        <inertial pos="0 0.02 0" mass="0.2" diaginertia="1e-4 1e-4 1e-4"/>
        <geom type="cylinder" size="0.025 0.02" quat="0.7071068 0.7071068 0 0" pos="0 0.02 0"/>
        <body name="RL_thigh" pos="0 0.045 0">
          <joint name="RL_hip_pitch" axis="0 1 0" range="-1.5 2.5"/>
          <inertial pos="0 0 -0.05" mass="0.25" diaginertia="6e-4 6e-4 1e-4"/>
          <geom type="capsule" size="0.015" fromto="0 0 0 0 0 -0.2"/>
          <body name="RL_calf" pos="0 0 -0.2">
            <joint name="RL_knee" axis="0 1 0" range="-2.6 -0.3"/>
            <inertial pos="0 0 -0.02" mass="0.225" diaginertia="4e-4 4e-4 2e-4"/>
            <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.09"/>
            <body name="RL_toe" pos="0 0 -0.09" euler="0 0.6 0">
              <joint name="RL_passive" class="passive"/>
              <inertial pos="0 0 -0.05" mass="0.1" diaginertia="5e-5 5e-5 1e-5"/>
              <geom type="capsule" size="0.01" fromto="0 0 0 0 0 -0.08"/>
              <geom name="RL_foot" class="foot" pos="0 0 -0.08"/>
              <site name="RL_foot" pos="0 0 -0.1" size="0.005"/>
              <site name="RL_foot_touch" pos="0 0 -0.08" size="0.025"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.18 -0.07 0">
        <joint name="RR_hip_abduction" axis="1 0 0" range="-0.6 0.6"/>
        <inertial pos="0 -0.02 0" mass="0.2" diaginertia="1e-4 1e-4 1e-4"/>
        <geom type="cylinder" size="0.025 0.02" quat="0.7071068 0.7071068 0 0" pos="0 -0.02 0"/>
        <body name="RR_thigh" pos="0 -0.045 0">
          <joint name="RR_hip_pitch" axis="0 1 0" range="-1.5 2.5"/>
          <inertial pos="0 0 -0.05" mass="0.25" diaginertia="6e-4 6e-4 1e-4"/>
          <geom type="capsule" size="0.015" fromto="0 0 0 0 0 -0.2"/>
          <body name="RR_calf" pos="0 0 -0.2">
            <joint name="RR_knee" axis="0 1 0" range="-2.6 -0.3"/>
            <inertial pos="0 0 -0.02" mass="0.225" diaginertia="4e-4 4e-4 2e-4"/>
            <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.09"/>
            <body name="RR_toe" pos="0 0 -0.09" euler="0 0.6 0">
              <joint name="RR_passive" class="passive"/>
              <inertial pos="0 0 -0.05" mass="0.1" diaginertia="5e-5 5e-5 1e-5"/>
              <geom type="capsule" size="0.01" fromto="0 0 0 0 0 -0.08"/>
              <geom name="RR_foot" class="foot" pos="0 0 -0.08"/>
              <site name="RR_foot" pos="0 0 -0.1" size="0.005"/>
              <site name="RR_foot_touch" pos="0 0 -0.08" size="0.025"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="FL_hip_abduction" joint="FL_hip_abduction" class="husky" inheritrange="1"/>
    <position name="FL_hip_pitch" joint="FL_hip_pitch" class="husky" inheritrange="1"/>
    <position name="FL_knee" joint="FL_knee" class="husky" inheritrange="1"/>
    <position name="FR_hip_abduction" joint="FR_hip_abduction" class="husky" inheritrange="1"/>
    <position name="FR_hip_pitch" joint="FR_hip_pitch" class="husky" inheritrange="1"/>
    <position name="FR_knee" joint="FR_knee" class="husky" inheritrange="1"/>
    <position name="RL_hip_abduction" joint="RL_hip_abduction" class="husky" inheritrange="1"/>
    <position name="RL_hip_pitch" joint="RL_hip_pitch" class="husky" inheritrange="1"/>
    <position name="RL_knee" joint="RL_knee" class="husky" inheritrange="1"/>
    <position name="RR_hip_abduction" joint="RR_hip_abduction" class="husky" inheritrange="1"/>
    <position name="RR_hip_pitch" joint="RR_hip_pitch" class="husky" inheritrange="1"/>
    <position name="RR_knee" joint="RR_knee" class="husky" inheritrange="1"/>
  </actuator>

  <sensor>
    <framequat name="base_quat" objtype="site" objname="imu"/>
    <gyro name="base_gyro" site="imu"/>
    <velocimeter name="base_linvel" site="imu"/>
    <accelerometer name="base_acc" site="imu"/>
    <touch name="FL_touch" site="FL_foot_touch"/>
    <touch name="FR_touch" site="FR_foot_touch"/>
    <touch name="RL_touch" site="RL_foot_touch"/>
    <touch name="RR_touch" site="RR_foot_touch"/>
  </sensor>

  <keyframe>
    <!-- Standing: hip_pitch 0.6, knee -1.2, passive 0; base height puts the soles on z = 0. -->
    <key name="stand" qpos="0 0 0.3393 1 0 0 0 0 0.6 -1.2 0 0 0.6 -1.2 0 0 0.6 -1.2 0 0 0.6 -1.2 0"/>
  </keyframe>
</mujoco>
