<?xml version="1.0"?>
<!--
  wam7: a 7-joint arm after the Barrett WAM (kinematics, link masses, joint and torque
  limits as gathered in the project's facts). Inertias are approximated from the link
  shapes (solid cylinders about the link axis, boxes for the wrist) - plausible, not
  measured data. Frames: z up; the base frame sits at the shoulder centre, which is
  mounted 0.84 m above the floor by the fixed joint `mount`. At q = 0 the arm points
  straight up. The cup and ball are not part of this file: they are a payload at
  `flange`, configured in config/robot.yaml and added identically by the MuJoCo
  model (ballcup_ros.sim.model) and the Pinocchio model (ballcup_ros.robot.dynamics).
  Reflected motor inertia (armature) has no URDF field: it lives in config/robot.yaml.
  This single file feeds both MuJoCo and Pinocchio.
-->
<robot name="wam7">
  <link name="world"/>
  <joint name="mount" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.84" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 -0.18" rpy="0 0 0"/>
      <mass value="27.55"/>
      <inertia ixx="0.40" ixy="0" ixz="0" iyy="0.40" iyz="0" izz="0.30"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <geometry><cylinder radius="0.12" length="0.30"/></geometry>
    </collision>
  </link>

  <!-- 1: shoulder yaw -->
  <joint name="wam_j1" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_yaw_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="3.0"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="shoulder_yaw_link">
    <inertial>
      <origin xyz="0 0 -0.10" rpy="0 0 0"/>
      <mass value="10.77"/>
      <inertia ixx="0.1350" ixy="0" ixz="0" iyy="0.1130" iyz="0" izz="0.0900"/>
    </inertial>
  </link>

  <!-- 2: shoulder pitch -->
  <joint name="wam_j2" type="revolute">
    <parent link="shoulder_yaw_link"/>
    <child link="shoulder_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.985" upper="1.985" effort="125" velocity="3.0"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="shoulder_pitch_link">
    <inertial>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <mass value="3.87"/>
      <inertia ixx="0.0214" ixy="0" ixz="0" iyy="0.0159" iyz="0" izz="0.0134"/>
    </inertial>
  </link>

  <!-- 3: upper-arm twist -->
  <joint name="wam_j3" type="revolute">
    <parent link="shoulder_pitch_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="40" velocity="4.0"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0.01 0 0.30" rpy="0 0 0"/>
      <mass value="1.80"/>
      <inertia ixx="0.0600" ixy="0" ixz="0" iyy="0.0600" iyz="0" izz="0.0030"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.28" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.45"/></geometry>
    </collision>
  </link>

  <!-- 4: elbow (lateral offset 0.045 m) -->
  <joint name="wam_j4" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.045 0 0.55" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="3.14" effort="60" velocity="4.0"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.03 0 0.14" rpy="0 0 0"/>
      <mass value="2.40"/>
      <inertia ixx="0.0250" ixy="0" ixz="0" iyy="0.0250" iyz="0" izz="0.0020"/>
    </inertial>
    <collision>
      <origin xyz="-0.045 0 0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.22"/></geometry>
    </collision>
  </link>

  <!-- 5: wrist yaw (forearm 0.30 m, offset back by 0.045 m) -->
  <joint name="wam_j5" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_yaw_link"/>
    <origin xyz="-0.045 0 0.30" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.55" upper="1.25" effort="5" velocity="6.0"/>
    <dynamics damping="0.02" friction="0"/>
  </joint>
  <link name="wrist_yaw_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.124"/>
      <inertia ixx="1.0e-4" ixy="0" ixz="0" iyy="1.0e-4" iyz="0" izz="0.8e-4"/>
    </inertial>
  </link>

  <!-- 6: wrist pitch -->
  <joint name="wam_j6" type="revolute">
    <parent link="wrist_yaw_link"/>
    <child link="wrist_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.571" upper="1.571" effort="5" velocity="6.0"/>
    <dynamics damping="0.02" friction="0"/>
  </joint>
  <link name="wrist_pitch_link">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.418"/>
      <inertia ixx="5.6e-4" ixy="0" ixz="0" iyy="3.9e-4" iyz="0" izz="4.3e-4"/>
    </inertial>
  </link>

  <!-- 7: wrist roll -->
  <joint name="wam_j7" type="revolute">
    <parent link="wrist_pitch_link"/>
    <child link="wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7" upper="2.7" effort="2" velocity="8.0"/>
    <dynamics damping="0.005" friction="0"/>
  </joint>
  <link name="wrist_roll_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.069"/>
      <inertia ixx="3.8e-5" ixy="0" ixz="0" iyy="3.8e-5" iyz="0" izz="7.4e-5"/>
    </inertial>
  </link>

  <!-- tool plate: where the cup is mounted -->
  <joint name="flange_joint" type="fixed">
    <parent link="wrist_roll_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>
</robot>
