<?xml version="1.0"?>
<!--
  exo_pneumatic: the two arms of the upper-limb exoskeleton, for robot_state_publisher, RViz and
  Foxglove (joint positions from /joint_states). ILLUSTRATIVE, NOT MEASURED: the link lengths,
  masses, centres of mass, inertias and visual shapes are plausible values for a drawing of the
  arm, not data of the prototype. docs/drive.md, "Launch and robot description", explains them.

  What agrees with config/exo_pneumatic.yaml (test/test_robot_description.py checks every item):
  * the 12 revolute joints left_j1 ... left_j6, right_j1 ... right_j6 (J1, J2 clavicle; J3, J4
    shoulder; J5, J6 elbow) and their limits lower = <joint>.lower_rad, upper = upper_rad;
  * velocity = robot_max_velocity_rad_s (0.6 rad/s), the drives' robot_in_charge speed;
  * effort = (supply_ceiling_pa - vacuum_floor_pa)(s1 + s2) r = 595 kPa x 1.529e-3 m^2 x 0.032 m
    = 29.112 N m, the largest torque a drive ever commands (an upper bound, illustrative);
  * damping = <joint>.viscous_nms_per_rad, friction = <joint>.coulomb_nm (the simulated plant's);
  * link <joint>_link (moved by <joint>) has mass = <joint>.mass_kg with its centre of mass
    com_m from the joint axis (perpendicular distance), and an inertia about the joint axis of
    <joint>.inertia_kgm2: a uniform inertia about the centre of mass of inertia_kgm2 - m com^2.
    As in the gravity model, each link carries the lumped mass its own joint lifts: the model
    treats each joint independently, so a dynamics engine summing the distal links of this tree
    would give proximal torques larger than the package's gravity model.

  Frames (REP 103): base_link at the sternal notch, x forward, y left, z up. At the zero pose
  (every joint at its stroke centre) the clavicles point sideways, the upper arms forward and
  horizontal, and the forearms up and forward at 75 deg of elbow flexion, so that the range of
  J5 (+-75 deg) runs from the straight arm (lower limit) to 150 deg of flexion. Collocated joints
  (J1 and J2 at the sternoclavicular joint, J3 and J4 at the shoulder, J5 and J6 at the elbow)
  share one point. Positive directions (illustrative; the prototype's are not documented):
  J1 elevation, J2 protraction, J3 flexion, J4 horizontal abduction, J5 flexion, J6 about the
  forearm, mirrored between the arms. Visual shapes only, no collision shapes.
-->
<robot name="exo_pneumatic">
  <material name="frame"><color rgba="0.6 0.6 0.65 1"/></material>
  <material name="segment"><color rgba="0.2 0.45 0.8 1"/></material>
  <material name="joint"><color rgba="0.9 0.55 0.1 1"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="-0.09 0 -0.22" rpy="0 0 0"/>
      <geometry><box size="0.18 0.3 0.44"/></geometry>
      <material name="frame"/>
    </visual>
  </link>

  <!-- left arm -->
  <link name="left_j1_link">
    <inertial>
      <origin xyz="0 0.1 0" rpy="0 0 0"/>
      <mass value="1.019716"/>
      <inertia ixx="0.00980284" ixy="0" ixz="0" iyy="0.00980284" iyz="0" izz="0.00980284"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.025"/></geometry>
      <material name="joint"/>
    </visual>
  </link>
  <joint name="left_j1" type="revolute">
    <parent link="base_link"/>
    <child link="left_j1_link"/>
    <origin xyz="0 0.02 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.1309" upper="0.1309" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="left_j2_link">
    <inertial>
      <origin xyz="0 0.1 0" rpy="0 0 0"/>
      <mass value="1.019716"/>
      <inertia ixx="0.00980284" ixy="0" ixz="0" iyy="0.00980284" iyz="0" izz="0.00980284"/>
    </inertial>
    <visual>
      <origin xyz="0 0.08 0" rpy="1.57079633 0 0"/>
      <geometry><cylinder radius="0.015" length="0.16"/></geometry>
      <material name="segment"/>
    </visual>
  </link>
  <joint name="left_j2" type="revolute">
    <parent link="left_j1_link"/>
    <child link="left_j2_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.1309" upper="0.1309" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="left_j3_link">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="1.631546"/>
      <inertia ixx="0.018028375" ixy="0" ixz="0" iyy="0.018028375" iyz="0" izz="0.018028375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="joint"/>
    </visual>
  </link>
  <joint name="left_j3" type="revolute">
    <parent link="left_j2_link"/>
    <child link="left_j3_link"/>
    <origin xyz="0 0.16 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.047198" upper="1.047198" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="left_j4_link">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="0.61183"/>
      <inertia ixx="0.081760625" ixy="0" ixz="0" iyy="0.081760625" iyz="0" izz="0.081760625"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.035" length="0.3"/></geometry>
      <material name="segment"/>
    </visual>
  </link>
  <joint name="left_j4" type="revolute">
    <parent link="left_j3_link"/>
    <child link="left_j4_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.047198" upper="1.047198" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="left_j5_link">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="1.359622"/>
      <inertia ixx="0.009408505" ixy="0" ixz="0" iyy="0.009408505" iyz="0" izz="0.009408505"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
      <material name="joint"/>
    </visual>
  </link>
  <joint name="left_j5" type="revolute">
    <parent link="left_j4_link"/>
    <child link="left_j5_link"/>
    <origin xyz="0.3 0 0" rpy="0 -1.308997 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.308997" upper="1.308997" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="left_j6_link">
    <inertial>
      <origin xyz="0.12 0 0.05" rpy="0 0 0"/>
      <mass value="1.019716"/>
      <inertia ixx="0.03745071" ixy="0" ixz="0" iyy="0.03745071" iyz="0" izz="0.03745071"/>
    </inertial>
    <visual>
      <origin xyz="0.125 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.03" length="0.25"/></geometry>
      <material name="segment"/>
    </visual>
  </link>
  <joint name="left_j6" type="revolute">
    <parent link="left_j5_link"/>
    <child link="left_j6_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.178097" upper="1.178097" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>

  <!-- right arm -->
  <link name="right_j1_link">
    <inertial>
      <origin xyz="0 -0.1 0" rpy="0 0 0"/>
      <mass value="1.019716"/>
      <inertia ixx="0.00980284" ixy="0" ixz="0" iyy="0.00980284" iyz="0" izz="0.00980284"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.025"/></geometry>
      <material name="joint"/>
    </visual>
  </link>
  <joint name="right_j1" type="revolute">
    <parent link="base_link"/>
    <child link="right_j1_link"/>
    <origin xyz="0 -0.02 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.1309" upper="0.1309" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="right_j2_link">
    <inertial>
      <origin xyz="0 -0.1 0" rpy="0 0 0"/>
      <mass value="1.019716"/>
      <inertia ixx="0.00980284" ixy="0" ixz="0" iyy="0.00980284" iyz="0" izz="0.00980284"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.08 0" rpy="1.57079633 0 0"/>
      <geometry><cylinder radius="0.015" length="0.16"/></geometry>
      <material name="segment"/>
    </visual>
  </link>
  <joint name="right_j2" type="revolute">
    <parent link="right_j1_link"/>
    <child link="right_j2_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.1309" upper="0.1309" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="right_j3_link">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="1.631546"/>
      <inertia ixx="0.018028375" ixy="0" ixz="0" iyy="0.018028375" iyz="0" izz="0.018028375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="joint"/>
    </visual>
  </link>
  <joint name="right_j3" type="revolute">
    <parent link="right_j2_link"/>
    <child link="right_j3_link"/>
    <origin xyz="0 -0.16 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.047198" upper="1.047198" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="right_j4_link">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="0.61183"/>
      <inertia ixx="0.081760625" ixy="0" ixz="0" iyy="0.081760625" iyz="0" izz="0.081760625"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.035" length="0.3"/></geometry>
      <material name="segment"/>
    </visual>
  </link>
  <joint name="right_j4" type="revolute">
    <parent link="right_j3_link"/>
    <child link="right_j4_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.047198" upper="1.047198" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="right_j5_link">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="1.359622"/>
      <inertia ixx="0.009408505" ixy="0" ixz="0" iyy="0.009408505" iyz="0" izz="0.009408505"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
      <material name="joint"/>
    </visual>
  </link>
  <joint name="right_j5" type="revolute">
    <parent link="right_j4_link"/>
    <child link="right_j5_link"/>
    <origin xyz="0.3 0 0" rpy="0 -1.308997 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.308997" upper="1.308997" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
  <link name="right_j6_link">
    <inertial>
      <origin xyz="0.12 0 0.05" rpy="0 0 0"/>
      <mass value="1.019716"/>
      <inertia ixx="0.03745071" ixy="0" ixz="0" iyy="0.03745071" iyz="0" izz="0.03745071"/>
    </inertial>
    <visual>
      <origin xyz="0.125 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.03" length="0.25"/></geometry>
      <material name="segment"/>
    </visual>
  </link>
  <joint name="right_j6" type="revolute">
    <parent link="right_j5_link"/>
    <child link="right_j6_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.178097" upper="1.178097" effort="29.112" velocity="0.6"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>
</robot>
