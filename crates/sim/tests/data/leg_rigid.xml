<!-- The same body and leg with both joints welded at the same angles, dropped onto the plane. -->
<mujoco model="leg_rigid">
  <option timestep="0.001" integrator="Euler"/>
  <worldbody>
    <geom name="ground" type="plane" size="5 5 0.1"/>
    <body name="base" pos="0 0 0.5">
      <freejoint/>
      <geom type="box" size="0.1 0.05 0.03" mass="3.0"/>
      <body name="thigh" pos="0.05 0 0" euler="0 0.4 0">
        
        <geom type="capsule" fromto="0 0 0 0 0 -0.15" size="0.02" mass="0.6"/>
        <body name="shank" pos="0 0 -0.15" euler="0 -0.9 0">
          
          <geom type="capsule" fromto="0 0 0 0 0 -0.15" size="0.015" mass="0.3"/>
          <geom type="sphere" pos="0 0 -0.15" size="0.02" mass="0.05"/>
          <site name="leg_foot" pos="0 0 -0.15"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
