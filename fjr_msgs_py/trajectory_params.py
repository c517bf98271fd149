"""Parameter specifications of the trajectory node (ROS-free data, as */node_params.py)."""

from __future__ import annotations

from fjr_msgs_py.guard_params import GUARD_SPECS
from fjr_params.spec import ParamSpec

TRAJECTORY_SPECS: list[ParamSpec] = [
    ParamSpec('joint_names', 'string_array', 'joints of the reference, in order'),
    ParamSpec('shape', 'string', 'cosine | setpoint | sine', default='cosine'),
    ParamSpec('amplitude_rad', 'double_array', 'amplitude A per joint [rad]'),
    ParamSpec(
        'omega_rad_per_s',
        'double',
        'angular frequency ω [rad/s]',
        default=0.6283185307179586,
        min=0.0,
        max=1e4,
    ),
    ParamSpec(
        'control_period_s',
        'double',
        'control period ε [s]; θd is evaluated at t_k = k ε',
        default=0.001,
        min=1e-6,
        max=1.0,
    ),
    ParamSpec(
        'mode',
        'string',
        'lockstep (progress from /clock) or realtime (t0 = stamp of '
        'the first /joint_states sample, then the wall clock)',
        default='lockstep',
    ),
    ParamSpec(
        'window_s',
        'double',
        'length of one /reference window [s] (rounded to whole '
        'control periods); the next window is published when the run enters the '
        'current one',
        default=0.5,
        min=1e-6,
        max=1e4,
    ),
    ParamSpec(
        'realtime.window_s',
        'double',
        'real time: the length of one /reference window '
        '[s] instead of window_s; short, so that a window is a small message (0.04 s: '
        '3.3 kB for 3 joints): over shared memory a 40 kB reliable sample stalls every '
        'reader for seconds or for good once a subscriber was SIGKILLed (docs/safety.md)',
        default=0.04,
        min=1e-6,
        max=1e4,
    ),
    *GUARD_SPECS,
]

#: What ``--help`` says beyond the parameters: the node's name and what it waits on.
TRAJECTORY_HELP = (
    'Node name: trajectory (the default; the controllers and the recorder expect it: their '
    'expected_publishers.reference). Lockstep: t_0 = 0, progress from /clock, which the driver '
    'must publish with every sample (without a /clock publisher the node reports an ERROR on '
    '/diagnostics). Real time: t_0 = the stamp of the first /joint_states sample, read '
    'RELIABLE, so a driver that waits for this subscription before its sample 0 fixes t_0 '
    'exactly.'
)
