# Physical parameters of the simulated arm (SPEC §1) for the `plant` node.
# ASSUMPTIONS: the paper's Tables 2-3 did not survive in our copy; these values are fjr's
# documented assumptions (SPEC §1), not the paper's. Standard DH: A_i = Rz(theta_i) Tz(d_i)
# Tx(a_i) Rx(alpha_i); base z vertical; gravity along -z0. Frame i sits at the distal end of
# link i. One entry per joint in every array.
plant:
  ros__parameters:
    joint_names: [joint1, joint2, joint3]
    gravity_mps2: 9.81
    dh:
      d_m: [0.4, 0.0, 0.0]
      a_m: [0.0, 0.5, 0.5]
      alpha_rad: [1.5707963267948966, 0.0, 0.0]
    link:
      mass_kg: [10.0, 5.0, 3.0]
      # centre of mass in frame i [m]
      com_x_m: [0.0, -0.25, -0.25]
      com_y_m: [-0.2, 0.0, 0.0]
      com_z_m: [0.0, 0.0, 0.0]
      # principal inertia about the CoM, axes of frame i [kg m^2]; products of inertia zero
      ixx_kgm2: [0.1, 0.01, 0.006]
      iyy_kgm2: [0.05, 0.105, 0.0625]
      izz_kgm2: [0.1, 0.105, 0.0625]
    motor:
      resistance_ohm: [1.26, 1.26, 1.26]
      inductance_h: [2.5e-4, 2.5e-4, 2.5e-4]
      back_emf_v_s_per_rad: [0.26, 0.26, 0.26]
      torque_constant_nm_per_a: [0.26, 0.26, 0.26]
      rotor_inertia_kgm2: [1.0e-5, 1.0e-5, 1.0e-5]
      rotor_damping_nm_s_per_rad: [1.0e-3, 1.0e-3, 1.0e-3]
      # theta ~= gear_ratio * theta_m
      gear_ratio: [0.01, 0.01, 0.01]
    joint:
      stiffness_nm_per_rad: [500.0, 500.0, 500.0]
    integrator:
      # RK4 substep bound: n = smallest integer with control_period_s / n <= max_substep_s
      max_substep_s: 1.0e-4
