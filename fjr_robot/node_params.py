"""Parameter specifications of the plant node (ROS-free data)."""

from __future__ import annotations

from fjr_msgs_py.guard_params import GUARD_SPECS
from fjr_params.spec import ParamSpec
from fjr_rt.thresholds import THRESHOLD_SPECS

_ARR = 'double_array'
_URDF = ' (unset with a robot_description)'
PLANT_SPECS: list[ParamSpec] = [
    ParamSpec(
        'robot_description',
        'string',
        'the arm as URDF text (links, revolute joints, '
        'inertials; fjr_robot/urdf.py); empty: the dh.* and link.* parameters give it',
        default='',
    ),
    ParamSpec(
        'joint_names',
        'string_array',
        'joint names, base to tip (unset with a robot_description: its revolute joints)',
        optional=True,
    ),
    ParamSpec(
        'gravity_mps2',
        'double',
        'gravity magnitude along -z0 [m/s^2]',
        default=9.81,
        min=0.0,
        max=100.0,
    ),
    ParamSpec('dh.d_m', _ARR, f'DH link offsets d [m]{_URDF}', optional=True),
    ParamSpec('dh.a_m', _ARR, f'DH link lengths a [m]{_URDF}', optional=True),
    ParamSpec('dh.alpha_rad', _ARR, f'DH link twists α [rad]{_URDF}', optional=True),
    ParamSpec('link.mass_kg', _ARR, f'link masses [kg]{_URDF}', optional=True),
    ParamSpec('link.com_x_m', _ARR, f'CoM x in frame i [m]{_URDF}', optional=True),
    ParamSpec('link.com_y_m', _ARR, f'CoM y in frame i [m]{_URDF}', optional=True),
    ParamSpec('link.com_z_m', _ARR, f'CoM z in frame i [m]{_URDF}', optional=True),
    ParamSpec(
        'link.ixx_kgm2',
        _ARR,
        f'principal inertia Ixx about the CoM [kg m^2]{_URDF}',
        optional=True,
    ),
    ParamSpec(
        'link.iyy_kgm2',
        _ARR,
        f'principal inertia Iyy about the CoM [kg m^2]{_URDF}',
        optional=True,
    ),
    ParamSpec(
        'link.izz_kgm2',
        _ARR,
        f'principal inertia Izz about the CoM [kg m^2]{_URDF}',
        optional=True,
    ),
    ParamSpec('motor.resistance_ohm', _ARR, 'armature resistance R [ohm]'),
    ParamSpec('motor.inductance_h', _ARR, 'armature inductance L [H]'),
    ParamSpec('motor.back_emf_v_s_per_rad', _ARR, 'back-emf constant kb [V s/rad]'),
    ParamSpec('motor.torque_constant_nm_per_a', _ARR, 'torque constant km [N m/A]'),
    ParamSpec('motor.rotor_inertia_kgm2', _ARR, 'rotor inertia J [kg m^2]'),
    ParamSpec('motor.rotor_damping_nm_s_per_rad', _ARR, 'rotor viscous damping B [N m s/rad]'),
    ParamSpec('motor.gear_ratio', _ARR, 'gear reduction r (θ ≈ r θm) [-]'),
    ParamSpec('joint.stiffness_nm_per_rad', _ARR, 'joint stiffness k [N m/rad]'),
    ParamSpec(
        'integrator.max_substep_s',
        'double',
        'RK4 substep bound [s]',
        default=1e-4,
        min=1e-9,
        max=1.0,
    ),
    ParamSpec(
        'disturbance.amplitude_v',
        'double',
        'pulse disturbance amplitude φ [V]',
        default=1.0,
        min=-1e3,
        max=1e3,
    ),
    ParamSpec(
        'disturbance.period_s', 'double', 'pulse period [s]', default=10.0, min=1e-6, max=1e6
    ),
    ParamSpec(
        'disturbance.on_time_s',
        'double',
        'pulse on-time per period [s]',
        default=5.0,
        min=0.0,
        max=1e6,
    ),
    ParamSpec(
        'sensor.encoder_counts_per_rev',
        'int',
        'encoder counts per revolution on θ and θm in /joint_states (0: the true angles)',
        default=0,
        min=0,
        max=2**31 - 1,
    ),
    ParamSpec(
        'sensor.noise_rad',
        'double',
        'σ of white noise on the published θ and θm [rad]',
        default=0.0,
        min=0.0,
        max=1.0,
    ),
    ParamSpec(
        'sensor.velocity',
        'string',
        'published θ̇, θ̇m: measured (the true ones) or '
        'difference (backward differences of the published angles over ε)',
        default='measured',
    ),
    ParamSpec('sensor.seed', 'int', 'seed of the sensor noise', default=0, min=0, max=2**31 - 1),
    ParamSpec(
        'control_period_s',
        'double',
        'control period ε: the plant advances this much per step [s]',
        default=0.001,
        min=1e-6,
        max=1.0,
    ),
    ParamSpec(
        'duration_s',
        'double',
        'simulated duration [s]; the node exits 0 at its end (0 = run until stopped)',
        default=0.0,
        min=0.0,
        max=1e7,
    ),
    ParamSpec(
        'mode',
        'string',
        'lockstep (simulated time, /clock, waits for every command) '
        'or realtime (wall clock at the control rate)',
        default='lockstep',
    ),
    ParamSpec(
        'lockstep.min_subscribers',
        'int',
        'wait until every state topic has this many '
        'subscribers (and every joint a command publisher) before step 0; in real time '
        'too, before the clock starts',
        default=1,
        min=0,
        max=1000,
    ),
    ParamSpec(
        'lockstep.command_timeout_s',
        'double',
        'wall time [s] to wait for the commands of one step before stopping the run with an error',
        default=10.0,
        min=1e-3,
        max=1e6,
    ),
    ParamSpec(
        'lockstep.retransmit_period_s',
        'double',
        'wall time [s] after which an unanswered state is published again (start-up races)',
        default=0.25,
        min=1e-3,
        max=1e3,
    ),
    ParamSpec(
        'realtime.command_timeout_s',
        'double',
        'a motor whose last command is older than this [s] gets 0 V',
        default=0.05,
        min=1e-6,
        max=1e3,
    ),
    ParamSpec(
        'lockstep.startup_timeout_s',
        'double',
        'wall time [s] to wait for the '
        'subscribers and command publishers before giving up (exit 5), both modes; '
        'also the answer timeout of step 0',
        default=120.0,
        min=1e-3,
        max=1e6,
    ),
    ParamSpec(
        'limits.theta_rad',
        'double',
        'divergence bound on |θ| [rad]',
        default=1e3,
        min=0.0,
        max=1e12,
    ),
    ParamSpec(
        'limits.theta_dot_rad_per_s',
        'double',
        'divergence bound on |θ̇| [rad/s]',
        default=1e4,
        min=0.0,
        max=1e12,
    ),
    ParamSpec(
        'limits.theta_m_rad',
        'double',
        'divergence bound on |θm| [rad]',
        default=1e6,
        min=0.0,
        max=1e12,
    ),
    ParamSpec(
        'limits.theta_m_dot_rad_per_s',
        'double',
        'divergence bound on |θ̇m| [rad/s]',
        default=1e6,
        min=0.0,
        max=1e12,
    ),
    ParamSpec(
        'limits.command_v',
        'double',
        'a voltage command with |v| above this [V] is '
        'rejected as garbage (the controllers saturate far below)',
        default=1e3,
        min=0.0,
        max=1e9,
    ),
    ParamSpec(
        'limits.current_a',
        'double',
        'divergence bound on |Ia| [A]',
        default=1e4,
        min=0.0,
        max=1e12,
    ),
    ParamSpec(
        'realtime.priority',
        'int',
        "real time: SCHED_FIFO priority of the plant's thread "
        '(where the OS allows; logged either way); 0 = normal scheduling',
        default=0,
        min=0,
        max=99,
    ),
    ParamSpec(
        'progress_period_s',
        'double',
        'wall period [s] of progress and timing diagnostics',
        default=2.0,
        min=0.01,
        max=1e4,
    ),
    *GUARD_SPECS,
    *THRESHOLD_SPECS,  # real time: the run's verdict at its end (shared with the manager)
]
