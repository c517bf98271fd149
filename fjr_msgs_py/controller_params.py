"""Parameter specifications of the voltage-controller node (ROS-free data).

The trajectory node's are :mod:`fjr_msgs_py.trajectory_params`.
"""

from __future__ import annotations

from fjr_msgs_py.guard_params import GUARD_SPECS
from fjr_params.spec import ParamSpec

CONTROLLER_SPECS: list[ParamSpec] = [
    ParamSpec('joint', 'string', 'name of the one joint this controller drives'),
    ParamSpec(
        'control_period_s',
        'double',
        "control period ε [s] (the paper's delay)",
        default=0.001,
        min=1e-6,
        max=1.0,
    ),
    ParamSpec(
        'kp',
        'double',
        'PID proportional gain kp [rad_motor/rad], > 0',
        min=0.0,
        max=1e7,
        read_only=False,
    ),
    ParamSpec(
        'kd',
        'double',
        'PID derivative gain kd [rad_motor s/rad], >= 0',
        min=0.0,
        max=1e7,
        read_only=False,
    ),
    ParamSpec(
        'ki',
        'double',
        'PID integral gain ki [rad_motor/(rad s)], >= 0',
        min=0.0,
        max=1e8,
        read_only=False,
    ),
    ParamSpec('beta', 'double', 'inner-loop gain β [1/s], > 0', min=0.0, max=1e6, read_only=False),
    ParamSpec(
        'kb_hat_v_s_per_rad',
        'double',
        'nominal back-emf constant k̂b [V s/rad], > 0',
        min=0.0,
        max=1e3,
        read_only=False,
    ),
    ParamSpec(
        'r_hat_ohm',
        'double',
        'nominal armature resistance R̂ [ohm] (v̂d only)',
        default=0.0,
        min=0.0,
        max=1e6,
        read_only=False,
    ),
    ParamSpec(
        'u_max_v', 'double', 'voltage limit u_max [V], > 0', min=0.0, max=1e4, read_only=False
    ),
    # the law's opt-in hardware settings (docs/hardware_law.md); each 0 = the paper's law
    ParamSpec(
        'hw.observer_bandwidth_rad_per_s',
        'double',
        'hardware: bandwidth ω_o [rad/s] of '
        'the joint observer estimating θ and θ̇ from the measured joint and rotor angles '
        '(lower: less encoder and noise ripple, slower correction of the model); 0 = θ, '
        'θ̇ as measured (the paper)',
        default=0.0,
        min=0.0,
        max=1e5,
        read_only=False,
    ),
    ParamSpec(
        'hw.observer_spring_rate_per_s2',
        'double',
        "hardware: the observer's model "
        'K̂/M̂ [1/s²] (joint stiffness over the link inertia it moves): the link '
        'accelerates by K̂/M̂ (r̂ θm − θ); 0 = no model (an α-β-γ tracker)',
        default=0.0,
        min=0.0,
        max=1e9,
        read_only=False,
    ),
    ParamSpec(
        'hw.observer_gear_ratio',
        'double',
        "hardware: the observer's gear ratio r̂ (θ ≈ r̂ θm)",
        default=0.01,
        min=0.0,
        max=1e3,
        read_only=False,
    ),
    ParamSpec(
        'hw.md_filter_s',
        'double',
        'hardware: time constant τ [s] of the low-pass '
        'filter whose output and exact derivative replace θmd and its backward '
        "difference (longer: smoother voltage, more inner-loop lag); 0 = the paper's "
        'difference',
        default=0.0,
        min=0.0,
        max=10.0,
        read_only=False,
    ),
    ParamSpec(
        'hw.md_filter_order',
        'int',
        'hardware: order of the θmd filter, 1 or 2 '
        '(critically damped; unstable from τ = 3 ms on in Sim 1)',
        default=1,
        min=1,
        max=2,
        read_only=False,
    ),
    ParamSpec(
        'hw.latency_s',
        'double',
        'hardware: known delay d [s] from a sample to its '
        'command taking effect, < 2 ε; > 0: v_{k-1} in the law is the mean voltage the '
        'motor received over the last interval; 0 = v_{k-1} (the paper)',
        default=0.0,
        min=0.0,
        max=1.0,
        read_only=False,
    ),
    ParamSpec(
        'hw.gap_aware',
        'bool',
        'hardware: an interval of n >= 2 control periods '
        '(samples the law did not get) is stepped by the observer and the θmd filter '
        'as n sub-steps, the measurements interpolated linearly at the missed '
        'instants; false = one step over the whole interval',
        default=False,
        read_only=False,
    ),
    ParamSpec(
        'hw.tde_filter_s',
        'double',
        'hardware: time constant [s] of a low-pass filter on '
        "the time-delay estimate v_{k-1} − k̂b θ̇m of the law (a disturbance observer's "
        'Q-filter): the law is U = that estimate + k̂b (θ̇md + β (θmd − θm)); 0 = the '
        "paper's unfiltered estimate",
        default=0.0,
        min=0.0,
        max=10.0,
        read_only=False,
    ),
    ParamSpec(
        'hw.received_voltage',
        'string',
        'hardware: v_{k-1} in the law from the '
        "hardware's record of what the motor received (docs/hardware_law.md): held = "
        'v_{k-1} itself, unless no command took effect for more than 2.5 of the '
        "law's intervals (a stall): then the voltage in force at the sample (no "
        'correction piles up on commands the motor never got); '
        'mean = the mean over the last interval (exact for any delay, but it puts the '
        "delay inside the law's sum); paper = v_{k-1} itself. Without a record: "
        'hw.latency_s',
        default='paper',
        choices=('paper', 'held', 'mean'),
        read_only=False,
    ),
    ParamSpec(
        'mode',
        'string',
        'lockstep (simulated time, one answer per plant step) or '
        'realtime (free running, ε measured from stamps)',
        default='lockstep',
    ),
    ParamSpec(
        'controller',
        'string',
        "the law: voltage (the paper's), cascade (position PID "
        '-> PI current loop) or composite (cascade + spring-deflection damping; '
        'fjr_controller/baselines.py)',
        default='voltage',
    ),
    # the baselines' gains (fjr_controller/baselines.py), live-tunable: name, description, max
    *(
        ParamSpec(
            f'cascade.{name}', 'double', text, default=default, min=0.0, max=hi, read_only=False
        )
        for name, text, default, hi in (
            ('kp_a_per_rad', 'cascade/composite: position gain [A/rad]', 0.0, 1e6),
            ('kd_a_s_per_rad', 'cascade/composite: velocity gain [A s/rad]', 0.0, 1e6),
            ('ki_a_per_rad_s', 'cascade/composite: integral gain [A/(rad s)]', 0.0, 1e7),
            (
                'kf_a_s_per_rad',
                'composite: deflection-rate damping kf [A s/rad] (0: plain cascade)',
                0.0,
                1e6,
            ),
            ('gear_ratio', 'cascade/composite: nominal gear ratio r (θ ≈ r θm), > 0', 0.01, 1e3),
            (
                'kpi_v_per_a',
                'cascade/composite: current-loop proportional gain [V/A], > 0',
                0.0,
                1e6,
            ),
            ('kii_v_per_a_s', 'cascade/composite: current-loop integral gain [V/(A s)]', 0.0, 1e8),
            ('i_max_a', 'cascade/composite: current-reference limit [A], > 0', 0.0, 1e5),
        )
    ),
    ParamSpec(
        'min_command_subscribers',
        'int',
        'lockstep: hold the first command until this '
        'many subscribers (plant, recorder) are matched',
        default=1,
        min=0,
        max=100,
    ),
    ParamSpec(
        'controller_state_every_n',
        'int',
        'publish /<joint>/controller_state for every '
        'n-th sample answered (lockstep: samples k with k mod n = 0); 0 = never',
        default=10,
        min=0,
        max=1000000,
    ),
    ParamSpec(
        'realtime.max_sample_age_periods',
        'double',
        'real time: a sample older than this '
        'many control periods on arrival (receipt clock minus stamp) is skipped, not '
        'answered late (a stalled transport; the newest sample always wins anyway); '
        '0 = never skip by age',
        default=2.0,
        min=0.0,
        max=1e6,
    ),
    ParamSpec(
        'realtime.priority',
        'int',
        "real time: SCHED_FIFO priority of the node's thread "
        '(where the OS allows; logged either way); 0 = normal scheduling',
        default=0,
        min=0,
        max=99,
    ),
    *GUARD_SPECS,
]
