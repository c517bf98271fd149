# Sim 1 (SPEC §4): beta=1, eps=1 ms, kp=500, kd=12, ki=200, kb_hat=0.95 kb, u_max=50 V,
# cosine reference, pulse disturbance.
# Node-name keyed ROS 2 parameters file: the same file configures the offline simulator
# (`fjr simulate sim1`) and the node graph (`--ros-args --params-file`), together with
# config/robot.yaml. `/**` holds what every node shares.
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
    joint_names: [joint1, joint2, joint3]
    shape: cosine
    amplitude_rad: [1.0, 1.0, 1.0]
    omega_rad_per_s: 0.6283185307179586
joint1_controller:
  ros__parameters:
    joint: joint1
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/robot.yaml)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
joint2_controller:
  ros__parameters:
    joint: joint2
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/robot.yaml)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
joint3_controller:
  ros__parameters:
    joint: joint3
    kp: 500.0
    kd: 12.0
    ki: 200.0
    beta: 1.0
    # 0.95 x k_b (k_b = 0.26 V s/rad in config/robot.yaml)
    kb_hat_v_s_per_rad: 0.247
    r_hat_ohm: 1.26
    u_max_v: 50.0
