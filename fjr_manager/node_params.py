"""Parameter specifications of the controller manager node (ROS-free data)."""

from __future__ import annotations

from fjr_params.spec import ParamSpec
from fjr_rt.thresholds import THRESHOLD_SPECS

#: Prefix of the parameters handed to the hardware class (``hardware.params.<name>``).
HARDWARE_PARAMS_PREFIX = 'hardware.params'

MANAGER_SPECS: list[ParamSpec] = [
    ParamSpec(
        'mode',
        'string',
        'lockstep (simulated time: each step when every controller '
        'answered; /clock) or realtime (the manager paces the loop on the wall clock)',
        default='lockstep',
    ),
    ParamSpec(
        'control_period_s',
        'double',
        'control period ε of the loop [s]',
        default=0.001,
        min=1e-6,
        max=1.0,
    ),
    ParamSpec(
        'duration_s',
        'double',
        'run length [s]; the manager exits at its end (0 = run until stopped)',
        default=0.0,
        min=0.0,
        max=1e7,
    ),
    ParamSpec(
        'robot_description',
        'string',
        'the robot as URDF text: its <ros2_control> '
        'block names the hardware plugin, its <param>s and the joints (fjr urdf writes '
        'one)',
        default='',
    ),
    ParamSpec(
        'joint_names',
        'string_array',
        'joints the loop drives (unset: the robot '
        "description's <ros2_control> joints, else hardware.params.joint_names)",
        optional=True,
    ),
    ParamSpec(
        'hardware.plugin',
        'string',
        'the hardware class: fjr/SimPlant, fjr/Mock, '
        "fjr/TopicBridge or package.module:Class ('': the robot description's "
        '<plugin>, else fjr/SimPlant); hardware.params.<name> are its parameters',
        default='',
    ),
    ParamSpec(
        'controllers',
        'string_array',
        'node names of the hosted controllers, one per '
        "joint in joint order (unset: '<joint>_controller')",
        optional=True,
    ),
    ParamSpec(
        'lockstep.min_subscribers',
        'int',
        'before step 0 (both modes), wait until /joint_states has this many subscribers',
        default=0,
        min=0,
        max=1000,
    ),
    ParamSpec(
        'lockstep.min_command_subscribers',
        'int',
        'before step 0, wait until every '
        'command topic (and controller-state topic) has this many subscribers (the '
        'recorder)',
        default=0,
        min=0,
        max=1000,
    ),
    ParamSpec(
        'lockstep.startup_timeout_s',
        'double',
        'wall time [s] to wait for those subscribers before giving up (exit 5)',
        default=120.0,
        min=1e-3,
        max=1e6,
    ),
    ParamSpec(
        'lockstep.reference_timeout_s',
        'double',
        'lockstep: wall time [s] a step may '
        'wait for a reference window before the run stops (exit 4)',
        default=10.0,
        min=1e-3,
        max=1e6,
    ),
    ParamSpec(
        'lockstep.clock_every_n',
        'int',
        'lockstep: publish /clock before every n-th '
        'sample, and before any sample whose reference has not arrived (1 = every '
        'sample; the trajectory node needs one per reference window)',
        default=1,
        min=1,
        max=1_000_000,
    ),
    ParamSpec(
        'realtime.command_timeout_s',
        'double',
        'real time: a motor whose controller has not answered for this long [s] gets 0 V',
        default=0.05,
        min=1e-6,
        max=1e3,
    ),
    ParamSpec(
        'realtime.reference_wait_s',
        'double',
        'real time: before the first period, '
        "wait up to this long [s] for every controller's first reference window (the "
        'trajectory node publishes its first point before the first sample), so that the '
        'first sample is answered; then start anyway; 0 = do not wait',
        default=10.0,
        min=0.0,
        max=1e3,
    ),
    ParamSpec(
        'realtime.priority',
        'int',
        'real time: SCHED_FIFO priority of the loop thread '
        '(where the OS allows; logged either way); 0 = normal scheduling',
        default=50,
        min=0,
        max=99,
    ),
    ParamSpec(
        'realtime.pin_cpu',
        'bool',
        'real time: run the loop on a CPU of its own (the last one) where the OS allows',
        default=True,
    ),
    ParamSpec(
        'realtime.other_threads_priority',
        'int',
        'real time: SCHED_FIFO priority of '
        "the process's other threads (DDS, executor), on the CPUs but the loop's, so "
        'that the load cannot preempt a thread holding a lock the loop waits for; '
        'fjr run gives the trajectory node 10 and the recorder 20 less, a '
        "fjr/TopicBridge driver 5 more (its sample and command are the loop's read and "
        'write); 0 = normal scheduling',
        default=40,
        min=0,
        max=98,
    ),
    ParamSpec(
        'fault_detection.io_deadline_s',
        'double',
        'real time: a hardware read or '
        'write longer than this [s] is a fault (checked at its return; a watchdog '
        "thread calls the hardware's on_error while one blocks past it); 0 = off (the "
        "hardware's own timeouts only, e.g. fjr/TopicBridge's realtime.sample_timeout_s, "
        'which a shorter deadline would pre-empt); from the first sample on',
        default=0.0,
        min=0.0,
        max=1e3,
    ),
    ParamSpec(
        'fault_detection.frozen_periods',
        'int',
        'a joint whose six measurements repeat '
        'bit for bit in this many consecutive samples, its motor driven (non-zero '
        'voltage) in each, is a fault (frozen encoder or bus; a joint at rest at 0 V '
        'reads the same legitimately; 0 = off)',
        default=50,
        min=0,
        max=1_000_000,
    ),
    ParamSpec(
        'on_fault',
        'string',
        'a hardware fault: stop (0 V on every motor, the run ends, '
        'exit 7), hold (0 V on every motor, the manager stops stepping and waits, '
        'reporting the fault, until it is stopped) or hold_joint (a non-finite or frozen '
        'measurement of some joints, not all: 0 V on those joints from then on, the '
        'others go on to the end, exit 7; every other fault: as stop)',
        default='stop',
        choices=('stop', 'hold', 'hold_joint'),
    ),
    ParamSpec(
        'on_controller_fault',
        'string',
        'a controller that raises or answers a '
        'non-finite voltage: stop (0 V on every motor, exit 10) or hold_joint (0 V on its '
        'joint from then on, the others go on; the run ends with exit 10)',
        default='stop',
        choices=('stop', 'hold_joint'),
    ),
    ParamSpec(
        'progress_period_s',
        'double',
        'wall period [s] of the statistics on /diagnostics and the progress log line',
        default=2.0,
        min=0.01,
        max=1e4,
    ),
    *THRESHOLD_SPECS,
]
