<!-- A ball dropped onto the plane: its foot site at the centre of mass, so Λ = m I and a
     plastic impact removes ½ m v². -->
<mujoco model="ball">
  <option timestep="0.001" integrator="Euler"/>
  <worldbody>
    <geom name="ground" type="plane" size="5 5 0.1"/>
    <body name="base" pos="0 0 0.3">
      <freejoint/>
      <geom type="sphere" size="0.05" mass="2.0"/>
      <site name="ball_foot" pos="0 0 0"/>
    </body>
  </worldbody>
</mujoco>
