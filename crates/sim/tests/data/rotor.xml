<!-- A rotor on a hinge, driven by a saturated servo, with no gravity and no damping: the
     known torque and velocity of the power test. -->
<mujoco model="rotor">
  <option gravity="0 0 0" timestep="0.001" integrator="Euler"/>
  <worldbody>
    <body name="base">
      <freejoint/>
      <inertial pos="0 0 0" mass="1e9" diaginertia="1e9 1e9 1e9"/>
      <body name="rotor">
        <joint name="spin" axis="0 0 1" armature="0.01"/>
        <inertial pos="0 0 0" mass="0.1" diaginertia="0.001 0.001 0.002"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position joint="spin" kp="1"/>
  </actuator>
</mujoco>
