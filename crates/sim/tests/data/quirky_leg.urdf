<?xml version="1.0"?>
<!-- A one-legged floating robot with the quirks real URDFs have: a massless root link, a
     massless link between two revolute joints, a fixed foot link whose inertia alone breaks
     the triangle inequality, a massless IMU frame, and meshes that do not exist. -->
<robot name="quirky_leg">
  <link name="base_link"/>
  <joint name="base_to_trunk" type="fixed">
    <parent link="base_link"/><child link="trunk"/>
    <origin xyz="0.01 0 0.02" rpy="0 0 0.1"/>
  </joint>
  <link name="trunk">
    <visual><geometry><mesh filename="package://quirky/meshes/trunk.dae"/></geometry></visual>
    <collision><geometry><box size="0.3 0.15 0.08"/></geometry></collision>
    <inertial>
      <origin xyz="0.02 -0.01 0.005" rpy="0.1 -0.2 0.3"/>
      <mass value="2.5"/>
      <inertia ixx="0.01" ixy="0.0005" ixz="-0.0002" iyy="0.03" iyz="0.0001" izz="0.035"/>
    </inertial>
  </link>
  <joint name="imu_joint" type="fixed">
    <parent link="trunk"/><child link="imu"/><origin xyz="0 0 0.03"/>
  </joint>
  <link name="imu"/>
  <joint name="hip_roll" type="revolute">
    <parent link="trunk"/><child link="hip_virtual"/>
    <origin xyz="0.12 0.06 -0.02" rpy="0.05 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.8" upper="0.8" effort="10" velocity="10"/>
  </joint>
  <link name="hip_virtual"/>
  <joint name="hip_pitch" type="revolute">
    <parent link="hip_virtual"/><child link="thigh"/>
    <origin xyz="0 0.03 0" rpy="0 0.2 0"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="10"/>
    <dynamics damping="0.01"/>
  </joint>
  <link name="thigh">
    <collision><geometry><mesh filename="package://quirky/meshes/thigh.stl"/></geometry></collision>
    <inertial>
      <origin xyz="0 0 -0.08"/>
      <mass value="0.4"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0003"/>
    </inertial>
  </link>
  <joint name="knee" type="revolute">
    <parent link="thigh"/><child link="calf"/>
    <origin xyz="0 0 -0.2"/>
    <axis xyz="0 1 0"/><limit lower="-2.6" upper="-0.2" effort="10" velocity="10"/>
  </joint>
  <link name="calf">
    <inertial>
      <origin xyz="0.005 0 -0.1" rpy="0 0.3 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.0009" ixy="0.00001" ixz="0" iyy="0.0009" iyz="0" izz="0.00005"/>
    </inertial>
  </link>
  <joint name="foot_fixed" type="fixed">
    <parent link="calf"/><child link="foot"/><origin xyz="0 0 -0.2"/>
  </joint>
  <link name="foot">
    <collision><geometry><sphere radius="0.02"/></geometry></collision>
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="5e-6"/>
    </inertial>
  </link>
</robot>
