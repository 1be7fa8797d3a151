<?xml version="1.0"?>
<!-- Test robot for the rigid-body algorithms: two branches under the root, fixed joints inside
     the tree (merged links that carry mass, a fixed link as the parent of a moving joint), a
     prismatic joint, a continuous joint, an axis not aligned with any frame axis, a negative axis,
     a massless intermediate body, rotated inertial frames and full inertia tensors. -->
<robot name="branchy">
  <link name="torso">
    <inertial>
      <origin xyz="0.02 -0.01 0.05" rpy="0.1 -0.2 0.3"/>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0.005" ixz="-0.003" iyy="0.06" iyz="0.004" izz="0.07"/>
    </inertial>
    <collision><geometry><box size="0.3 0.2 0.1"/></geometry></collision>
  </link>
  <link name="sensor">
    <inertial>
      <origin xyz="0.01 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="sensor_mount" type="fixed">
    <origin xyz="0.1 0.05 0.08" rpy="0.3 0.2 -0.4"/>
    <parent link="torso"/>
    <child link="sensor"/>
  </joint>

  <link name="l_upper">
    <inertial>
      <origin xyz="0 0.1 0" rpy="0.5 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.004" iyz="0.0005" izz="0.011"/>
    </inertial>
  </link>
  <joint name="l_shoulder" type="revolute">
    <origin xyz="0.1 0.12 0.02" rpy="0.2 0 0.1"/>
    <parent link="torso"/>
    <child link="l_upper"/>
    <axis xyz="0.3 0.5 0.81"/>
    <limit lower="-2" upper="2" effort="30" velocity="10"/>
  </joint>
  <link name="l_upper_pad">
    <inertial>
      <origin xyz="0.02 0.0 -0.01" rpy="0 0.4 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0005"/>
    </inertial>
  </link>
  <joint name="l_pad_mount" type="fixed">
    <origin xyz="0 0.2 0" rpy="0 0 0.6"/>
    <parent link="l_upper"/>
    <child link="l_upper_pad"/>
  </joint>
  <link name="l_fore">
    <inertial>
      <origin xyz="0.08 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/>
    </inertial>
  </link>
  <joint name="l_slide" type="prismatic">
    <origin xyz="0.03 0.02 0" rpy="0 0.1 0"/>
    <parent link="l_upper_pad"/>
    <child link="l_fore"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.2" effort="100" velocity="1"/>
  </joint>
  <link name="l_hand">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="l_wrist" type="continuous">
    <origin xyz="0.16 0 0" rpy="0 1.57 0"/>
    <parent link="l_fore"/>
    <child link="l_hand"/>
    <axis xyz="0 0 1"/>
    <limit effort="5" velocity="20"/>
  </joint>
  <link name="l_tip"/>
  <joint name="l_tip_joint" type="fixed">
    <origin xyz="0 0.01 0.07" rpy="0.1 0.2 0.3"/>
    <parent link="l_hand"/>
    <child link="l_tip"/>
  </joint>

  <link name="r_thigh">
    <inertial>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.008" ixy="0" ixz="0.0002" iyy="0.008" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="r_hip" type="revolute">
    <origin xyz="-0.1 -0.1 -0.05" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="r_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="50" velocity="10"/>
  </joint>
  <link name="r_shin">
    <inertial>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.0005"/>
    </inertial>
  </link>
  <joint name="r_knee" type="revolute">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="r_thigh"/>
    <child link="r_shin"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2" upper="0.5" effort="50" velocity="10"/>
  </joint>
  <link name="r_foot"/>
  <joint name="r_foot_joint" type="fixed">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="r_shin"/>
    <child link="r_foot"/>
  </joint>

  <link name="z_gimbal"/>
  <joint name="z_yaw" type="revolute">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="z_gimbal"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="2" velocity="5"/>
  </joint>
  <link name="z_cam">
    <inertial>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="z_pitch" type="revolute">
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <parent link="z_gimbal"/>
    <child link="z_cam"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="2" velocity="5"/>
  </joint>
</robot>
