# Sim 1's controller (SPEC §4: beta=1, eps=1 ms, kp=500, kd=12, ki=200, kb_hat=0.95 kb,
# u_max=50 V, cosine reference, pulse disturbance) on a six-joint arm read from a URDF:
# config/arm6.urdf (links, joints, inertials, and the motors, gears and springs of its
# <ros2_control> block). `fjr simulate arm6` and `fjr run arm6` use that robot; any other
# with --robot FILE (a URDF or a robot params file naming the same six joints).
/**:
  ros__parameters:
    control_period_s: 0.001
plant:
  ros__parameters:
    duration_s: 20.0
    disturbance:
      amplitude_v: 1.0
      period_s: 10.0
      on_time_s: 5.0
trajectory:
  ros__parameters:
    joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
    shape: cosine
    amplitude_rad: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    omega_rad_per_s: 0.6283185307179586
shoulder_pan_joint_controller:
  ros__parameters:
    joint: shoulder_pan_joint
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/arm6.urdf)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
shoulder_lift_joint_controller:
  ros__parameters:
    joint: shoulder_lift_joint
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/arm6.urdf)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
elbow_joint_controller:
  ros__parameters:
    joint: elbow_joint
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/arm6.urdf)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
wrist_1_joint_controller:
  ros__parameters:
    joint: wrist_1_joint
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/arm6.urdf)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
wrist_2_joint_controller:
  ros__parameters:
    joint: wrist_2_joint
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/arm6.urdf)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
wrist_3_joint_controller:
  ros__parameters:
    joint: wrist_3_joint
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/arm6.urdf)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
