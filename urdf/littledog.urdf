<?xml version="1.0"?>
<!-- LittleDog-like quadruped (Stolle 2008, thesis §1.2.2), written by stack.dog.model.urdf_xml().
     Do not edit by hand: change stack/dog/model.py and run
       .venv/bin/python -c 'from stack.dog.model import write_urdf; write_urdf()'
     Parameters and their sources: docs/littledog.md. Frames: x forward, y left, z up; zero pose =
     legs straight down. PyBullet: load with URDF_USE_INERTIA_FROM_FILE. -->
<robot name="littledog">
  <material name="body_grey"><color rgba="0.3 0.3 0.33 1"/></material>
  <material name="hip_dark"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="leg_blue"><color rgba="0.2 0.35 0.6 1"/></material>
  <material name="foot_red"><color rgba="0.75 0.2 0.15 1"/></material>

  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.001625" ixy="0" ixz="0" iyy="0.009178" iyz="0" izz="0.008794"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.34 0.12 0.14"/></geometry>
      <material name="body_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.34 0.12 0.14"/></geometry>
    </collision>
  </link>

  <!-- FL: front left leg -->
  <joint name="FL_hip_roll" type="revolute">
    <origin xyz="0.101 0.03625 0" rpy="0 0 0"/>
    <parent link="body"/>
    <child link="FL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.6" upper="0.6" effort="3.0" velocity="12.0"/>
  </joint>
  <link name="FL_hip">
    <inertial>
      <origin xyz="0 0.0029 0" rpy="0 0 0"/>
      <mass value="0.0623"/>
      <inertia ixx="4e-06" ixy="0" ixz="0" iyy="1.5e-05" iyz="0" izz="1.5e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0.015 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.016" length="0.03"/></geometry>
      <material name="hip_dark"/>
    </visual>
  </link>
  <joint name="FL_hip_pitch" type="revolute">
    <origin xyz="0 0.0236 0" rpy="0 0 0"/>
    <parent link="FL_hip"/>
    <child link="FL_upper_leg"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.5" upper="2.4" effort="3.0" velocity="12.0"/>
  </joint>
  <link name="FL_upper_leg">
    <inertial>
      <origin xyz="0 0 -0.0166" rpy="0 0 0"/>
      <mass value="0.1279"/>
      <inertia ixx="8.2e-05" ixy="0" ixz="0" iyy="8.9e-05" iyz="0" izz="1.5e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03755" rpy="0 0 0"/>
      <geometry><capsule radius="0.011" length="0.0751"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03755" rpy="0 0 0"/>
      <geometry><capsule radius="0.011" length="0.0751"/></geometry>
    </collision>
  </link>
  <joint name="FL_knee" type="revolute">
    <origin xyz="0 0 -0.0751" rpy="0 0 0"/>
    <parent link="FL_upper_leg"/>
    <child link="FL_lower_leg"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1" upper="1.0" effort="1.5" velocity="12.0"/>
  </joint>
  <link name="FL_lower_leg">
    <inertial>
      <origin xyz="0 0 -0.0202" rpy="0 0 0"/>
      <mass value="0.0464"/>
      <inertia ixx="3.8e-05" ixy="0" ixz="0" iyy="3.5e-05" iyz="0" izz="4e-06"/>
    </inertial>
    <visual>
      <origin xyz="-0.010652023210918304 0 -0.03959336929341332" rpy="0 0.2628126818012631 0"/>
      <geometry><capsule radius="0.008" length="0.08200245095094529"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="-0.010652023210918304 0 -0.03959336929341332" rpy="0 0.2628126818012631 0"/>
      <geometry><capsule radius="0.008" length="0.08200245095094529"/></geometry>
    </collision>
  </link>
  <joint name="FL_foot_fixed" type="fixed">
    <origin xyz="-0.0265 0 -0.0985" rpy="0 0 0"/>
    <parent link="FL_lower_leg"/>
    <child link="FL_foot"/>
  </joint>
  <link name="FL_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0103"/></geometry>
      <material name="foot_red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0103"/></geometry>
    </collision>
  </link>

  <!-- FR: front right leg -->
  <joint name="FR_hip_roll" type="revolute">
    <origin xyz="0.101 -0.03625 0" rpy="0 0 0"/>
    <parent link="body"/>
    <child link="FR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.6" upper="0.6" effort="3.0" velocity="12.0"/>
  </joint>
  <link name="FR_hip">
    <inertial>
      <origin xyz="0 -0.0029 0" rpy="0 0 0"/>
      <mass value="0.0623"/>
      <inertia ixx="4e-06" ixy="0" ixz="0" iyy="1.5e-05" iyz="0" izz="1.5e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.015 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.016" length="0.03"/></geometry>
      <material name="hip_dark"/>
    </visual>
  </link>
  <joint name="FR_hip_pitch" type="revolute">
    <origin xyz="0 -0.0236 0" rpy="0 0 0"/>
    <parent link="FR_hip"/>
    <child link="FR_upper_leg"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.5" upper="2.4" effort="3.0" velocity="12.0"/>
  </joint>
  <link name="FR_upper_leg">
    <inertial>
      <origin xyz="0 0 -0.0166" rpy="0 0 0"/>
      <mass value="0.1279"/>
      <inertia ixx="8.2e-05" ixy="0" ixz="0" iyy="8.9e-05" iyz="0" izz="1.5e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03755" rpy="0 0 0"/>
      <geometry><capsule radius="0.011" length="0.0751"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03755" rpy="0 0 0"/>
      <geometry><capsule radius="0.011" length="0.0751"/></geometry>
    </collision>
  </link>
  <joint name="FR_knee" type="revolute">
    <origin xyz="0 0 -0.0751" rpy="0 0 0"/>
    <parent link="FR_upper_leg"/>
    <child link="FR_lower_leg"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1" upper="1.0" effort="1.5" velocity="12.0"/>
  </joint>
  <link name="FR_lower_leg">
    <inertial>
      <origin xyz="0 0 -0.0202" rpy="0 0 0"/>
      <mass value="0.0464"/>
      <inertia ixx="3.8e-05" ixy="0" ixz="0" iyy="3.5e-05" iyz="0" izz="4e-06"/>
    </inertial>
    <visual>
      <origin xyz="-0.010652023210918304 0 -0.03959336929341332" rpy="0 0.2628126818012631 0"/>
      <geometry><capsule radius="0.008" length="0.08200245095094529"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="-0.010652023210918304 0 -0.03959336929341332" rpy="0 0.2628126818012631 0"/>
      <geometry><capsule radius="0.008" length="0.08200245095094529"/></geometry>
    </collision>
  </link>
  <joint name="FR_foot_fixed" type="fixed">
    <origin xyz="-0.0265 0 -0.0985" rpy="0 0 0"/>
    <parent link="FR_lower_leg"/>
    <child link="FR_foot"/>
  </joint>
  <link name="FR_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0103"/></geometry>
      <material name="foot_red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0103"/></geometry>
    </collision>
  </link>

  <!-- HL: hind left leg -->
  <joint name="HL_hip_roll" type="revolute">
    <origin xyz="-0.101 0.03625 0" rpy="0 0 0"/>
    <parent link="body"/>
    <child link="HL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.6" upper="0.6" effort="3.0" velocity="12.0"/>
  </joint>
  <link name="HL_hip">
    <inertial>
      <origin xyz="0 0.0029 0" rpy="0 0 0"/>
      <mass value="0.0623"/>
      <inertia ixx="4e-06" ixy="0" ixz="0" iyy="1.5e-05" iyz="0" izz="1.5e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0.015 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.016" length="0.03"/></geometry>
      <material name="hip_dark"/>
    </visual>
  </link>
  <joint name="HL_hip_pitch" type="revolute">
    <origin xyz="0 0.0236 0" rpy="0 0 0"/>
    <parent link="HL_hip"/>
    <child link="HL_upper_leg"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="3.5" effort="3.0" velocity="12.0"/>
  </joint>
  <link name="HL_upper_leg">
    <inertial>
      <origin xyz="0 0 -0.0166" rpy="0 0 0"/>
      <mass value="0.1279"/>
      <inertia ixx="8.2e-05" ixy="0" ixz="0" iyy="8.9e-05" iyz="0" izz="1.5e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03755" rpy="0 0 0"/>
      <geometry><capsule radius="0.011" length="0.0751"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03755" rpy="0 0 0"/>
      <geometry><capsule radius="0.011" length="0.0751"/></geometry>
    </collision>
  </link>
  <joint name="HL_knee" type="revolute">
    <origin xyz="0 0 -0.0751" rpy="0 0 0"/>
    <parent link="HL_upper_leg"/>
    <child link="HL_lower_leg"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="3.1" effort="1.5" velocity="12.0"/>
  </joint>
  <link name="HL_lower_leg">
    <inertial>
      <origin xyz="0 0 -0.0202" rpy="0 0 0"/>
      <mass value="0.0464"/>
      <inertia ixx="3.8e-05" ixy="0" ixz="0" iyy="3.5e-05" iyz="0" izz="4e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.010652023210918304 0 -0.03959336929341332" rpy="0 -0.2628126818012631 0"/>
      <geometry><capsule radius="0.008" length="0.08200245095094529"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0.010652023210918304 0 -0.03959336929341332" rpy="0 -0.2628126818012631 0"/>
      <geometry><capsule radius="0.008" length="0.08200245095094529"/></geometry>
    </collision>
  </link>
  <joint name="HL_foot_fixed" type="fixed">
    <origin xyz="0.0265 0 -0.0985" rpy="0 0 0"/>
    <parent link="HL_lower_leg"/>
    <child link="HL_foot"/>
  </joint>
  <link name="HL_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0103"/></geometry>
      <material name="foot_red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0103"/></geometry>
    </collision>
  </link>

  <!-- HR: hind right leg -->
  <joint name="HR_hip_roll" type="revolute">
    <origin xyz="-0.101 -0.03625 0" rpy="0 0 0"/>
    <parent link="body"/>
    <child link="HR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.6" upper="0.6" effort="3.0" velocity="12.0"/>
  </joint>
  <link name="HR_hip">
    <inertial>
      <origin xyz="0 -0.0029 0" rpy="0 0 0"/>
      <mass value="0.0623"/>
      <inertia ixx="4e-06" ixy="0" ixz="0" iyy="1.5e-05" iyz="0" izz="1.5e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.015 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.016" length="0.03"/></geometry>
      <material name="hip_dark"/>
    </visual>
  </link>
  <joint name="HR_hip_pitch" type="revolute">
    <origin xyz="0 -0.0236 0" rpy="0 0 0"/>
    <parent link="HR_hip"/>
    <child link="HR_upper_leg"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="3.5" effort="3.0" velocity="12.0"/>
  </joint>
  <link name="HR_upper_leg">
    <inertial>
      <origin xyz="0 0 -0.0166" rpy="0 0 0"/>
      <mass value="0.1279"/>
      <inertia ixx="8.2e-05" ixy="0" ixz="0" iyy="8.9e-05" iyz="0" izz="1.5e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03755" rpy="0 0 0"/>
      <geometry><capsule radius="0.011" length="0.0751"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03755" rpy="0 0 0"/>
      <geometry><capsule radius="0.011" length="0.0751"/></geometry>
    </collision>
  </link>
  <joint name="HR_knee" type="revolute">
    <origin xyz="0 0 -0.0751" rpy="0 0 0"/>
    <parent link="HR_upper_leg"/>
    <child link="HR_lower_leg"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="3.1" effort="1.5" velocity="12.0"/>
  </joint>
  <link name="HR_lower_leg">
    <inertial>
      <origin xyz="0 0 -0.0202" rpy="0 0 0"/>
      <mass value="0.0464"/>
      <inertia ixx="3.8e-05" ixy="0" ixz="0" iyy="3.5e-05" iyz="0" izz="4e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.010652023210918304 0 -0.03959336929341332" rpy="0 -0.2628126818012631 0"/>
      <geometry><capsule radius="0.008" length="0.08200245095094529"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0.010652023210918304 0 -0.03959336929341332" rpy="0 -0.2628126818012631 0"/>
      <geometry><capsule radius="0.008" length="0.08200245095094529"/></geometry>
    </collision>
  </link>
  <joint name="HR_foot_fixed" type="fixed">
    <origin xyz="0.0265 0 -0.0985" rpy="0 0 0"/>
    <parent link="HR_lower_leg"/>
    <child link="HR_foot"/>
  </joint>
  <link name="HR_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0103"/></geometry>
      <material name="foot_red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0103"/></geometry>
    </collision>
  </link>
</robot>
