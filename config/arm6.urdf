<?xml version="1.0"?>
<!-- fjr example: a six-joint arm (UR5-like geometry in the style of ur_description 1.x:
     joint axes along y and z, origins with rpy, a gripper on a fixed joint) with the
     motors, gear and joint springs of config/robot.yaml on every joint.
     `fjr simulate arm6` runs Sim 1's controller on it (config/scenarios/arm6.yaml). -->
<robot name="fjr_arm6">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00443" iyz="0" izz="0.0072"/>
    </inertial>
  </link>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.7"/>
      <inertia ixx="0.010267" ixy="0" ixz="0" iyy="0.010267" iyz="0" izz="0.00666"/>
    </inertial>
  </link>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0 0 0.28" rpy="0 0 0"/>
      <mass value="8.393"/>
      <inertia ixx="0.22689" ixy="0" ixz="0" iyy="0.22689" iyz="0" izz="0.0151074"/>
    </inertial>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <mass value="2.275"/>
      <inertia ixx="0.049443" ixy="0" ixz="0" iyy="0.049443" iyz="0" izz="0.004095"/>
    </inertial>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.0025599" ixy="0" ixz="0" iyy="0.0025599" iyz="0" izz="0.0021942"/>
    </inertial>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.0025599" ixy="0" ixz="0" iyy="0.0025599" iyz="0" izz="0.0021942"/>
    </inertial>
  </link>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1879"/>
      <inertia ixx="9.85e-05" ixy="0" ixz="0" iyy="9.85e-05" iyz="0" izz="0.0001321"/>
    </inertial>
  </link>
  <link name="gripper_link">
    <inertial>
      <origin xyz="0 0.05 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0006" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0006"/>
    </inertial>
  </link>
  <link name="tool0"/>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.15"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.15"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.15"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.15"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.15"/>
  </joint>
  <joint name="wrist_3_joint" type="continuous">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="gripper_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="gripper_link"/>
    <origin xyz="0 0.0823 0" rpy="0 0 1.5707963267948966"/>
  </joint>
  <joint name="tool0_joint" type="fixed">
    <parent link="gripper_link"/>
    <child link="tool0"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
  </joint>
  <ros2_control name="fjr" type="system">
    <hardware>
      <plugin>fjr/SimPlant</plugin>
    </hardware>
    <joint name="shoulder_pan_joint">
      <command_interface name="voltage"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="motor_position"/>
      <state_interface name="motor_velocity"/>
      <state_interface name="current"/>
      <param name="resistance_ohm">1.26</param>
      <param name="inductance_h">0.00025</param>
      <param name="back_emf_v_s_per_rad">0.26</param>
      <param name="torque_constant_nm_per_a">0.26</param>
      <param name="rotor_inertia_kgm2">1e-05</param>
      <param name="rotor_damping_nm_s_per_rad">0.001</param>
      <param name="stiffness_nm_per_rad">500.0</param>
    </joint>
    <joint name="shoulder_lift_joint">
      <command_interface name="voltage"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="motor_position"/>
      <state_interface name="motor_velocity"/>
      <state_interface name="current"/>
      <param name="resistance_ohm">1.26</param>
      <param name="inductance_h">0.00025</param>
      <param name="back_emf_v_s_per_rad">0.26</param>
      <param name="torque_constant_nm_per_a">0.26</param>
      <param name="rotor_inertia_kgm2">1e-05</param>
      <param name="rotor_damping_nm_s_per_rad">0.001</param>
      <param name="stiffness_nm_per_rad">500.0</param>
    </joint>
    <joint name="elbow_joint">
      <command_interface name="voltage"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="motor_position"/>
      <state_interface name="motor_velocity"/>
      <state_interface name="current"/>
      <param name="resistance_ohm">1.26</param>
      <param name="inductance_h">0.00025</param>
      <param name="back_emf_v_s_per_rad">0.26</param>
      <param name="torque_constant_nm_per_a">0.26</param>
      <param name="rotor_inertia_kgm2">1e-05</param>
      <param name="rotor_damping_nm_s_per_rad">0.001</param>
      <param name="stiffness_nm_per_rad">500.0</param>
    </joint>
    <joint name="wrist_1_joint">
      <command_interface name="voltage"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="motor_position"/>
      <state_interface name="motor_velocity"/>
      <state_interface name="current"/>
      <param name="resistance_ohm">1.26</param>
      <param name="inductance_h">0.00025</param>
      <param name="back_emf_v_s_per_rad">0.26</param>
      <param name="torque_constant_nm_per_a">0.26</param>
      <param name="rotor_inertia_kgm2">1e-05</param>
      <param name="rotor_damping_nm_s_per_rad">0.001</param>
      <param name="stiffness_nm_per_rad">500.0</param>
    </joint>
    <joint name="wrist_2_joint">
      <command_interface name="voltage"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="motor_position"/>
      <state_interface name="motor_velocity"/>
      <state_interface name="current"/>
      <param name="resistance_ohm">1.26</param>
      <param name="inductance_h">0.00025</param>
      <param name="back_emf_v_s_per_rad">0.26</param>
      <param name="torque_constant_nm_per_a">0.26</param>
      <param name="rotor_inertia_kgm2">1e-05</param>
      <param name="rotor_damping_nm_s_per_rad">0.001</param>
      <param name="stiffness_nm_per_rad">500.0</param>
    </joint>
    <joint name="wrist_3_joint">
      <command_interface name="voltage"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="motor_position"/>
      <state_interface name="motor_velocity"/>
      <state_interface name="current"/>
      <param name="resistance_ohm">1.26</param>
      <param name="inductance_h">0.00025</param>
      <param name="back_emf_v_s_per_rad">0.26</param>
      <param name="torque_constant_nm_per_a">0.26</param>
      <param name="rotor_inertia_kgm2">1e-05</param>
      <param name="rotor_damping_nm_s_per_rad">0.001</param>
      <param name="stiffness_nm_per_rad">500.0</param>
    </joint>
    <transmission name="shoulder_pan_joint_transmission">
      <plugin>transmission_interface/SimpleTransmission</plugin>
      <actuator name="shoulder_pan_joint_motor" role="actuator1"/>
      <joint name="shoulder_pan_joint" role="joint1">
        <mechanical_reduction>100.0</mechanical_reduction>
      </joint>
    </transmission>
    <transmission name="shoulder_lift_joint_transmission">
      <plugin>transmission_interface/SimpleTransmission</plugin>
      <actuator name="shoulder_lift_joint_motor" role="actuator1"/>
      <joint name="shoulder_lift_joint" role="joint1">
        <mechanical_reduction>100.0</mechanical_reduction>
      </joint>
    </transmission>
    <transmission name="elbow_joint_transmission">
      <plugin>transmission_interface/SimpleTransmission</plugin>
      <actuator name="elbow_joint_motor" role="actuator1"/>
      <joint name="elbow_joint" role="joint1">
        <mechanical_reduction>100.0</mechanical_reduction>
      </joint>
    </transmission>
    <transmission name="wrist_1_joint_transmission">
      <plugin>transmission_interface/SimpleTransmission</plugin>
      <actuator name="wrist_1_joint_motor" role="actuator1"/>
      <joint name="wrist_1_joint" role="joint1">
        <mechanical_reduction>100.0</mechanical_reduction>
      </joint>
    </transmission>
    <transmission name="wrist_2_joint_transmission">
      <plugin>transmission_interface/SimpleTransmission</plugin>
      <actuator name="wrist_2_joint_motor" role="actuator1"/>
      <joint name="wrist_2_joint" role="joint1">
        <mechanical_reduction>100.0</mechanical_reduction>
      </joint>
    </transmission>
    <transmission name="wrist_3_joint_transmission">
      <plugin>transmission_interface/SimpleTransmission</plugin>
      <actuator name="wrist_3_joint_motor" role="actuator1"/>
      <joint name="wrist_3_joint" role="joint1">
        <mechanical_reduction>100.0</mechanical_reduction>
      </joint>
    </transmission>
  </ros2_control>
</robot>
