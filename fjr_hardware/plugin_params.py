"""The parameters of the test plugins ``fjr/Mock`` and ``fjr/Faulty`` (ROS-free data).

What they do: :mod:`fjr_hardware.mock`, :mod:`fjr_hardware.faulty`. The three fault
counters both take are declared once, here, and listed in both.
"""

from __future__ import annotations

from fjr_params.spec import ParamSpec

_AT = 'the k-th (from 0; -1: never) '
_READ_ERROR_AT = ParamSpec(
    'fault.read_error_at', 'int', _AT + 'read raises HardwareError', default=-1, min=-1
)
_WRITE_ERROR_AT = ParamSpec(
    'fault.write_error_at', 'int', _AT + 'write raises HardwareError', default=-1, min=-1
)
_NAN_AT = ParamSpec(
    'fault.nan_at',
    'int',
    _AT + 'sample has NaN angles (Faulty: on fault.joint)',
    default=-1,
    min=-1,
)

MOCK_SPECS: list[ParamSpec] = [
    ParamSpec('amps_per_volt', 'double', 'current per written volt a [A/V]', default=1.0),
    ParamSpec(
        'rad_per_s_per_volt', 'double', 'velocity per written volt b [rad/(s V)]', default=1.0
    ),
    ParamSpec('max_log', 'int', 'writes kept in Mock.writes', default=1_000_000, min=0),
    _READ_ERROR_AT,
    _NAN_AT,
    _WRITE_ERROR_AT,
]

FAULTY_SPECS: list[ParamSpec] = [
    ParamSpec(
        'faulty.plugin',
        'string',
        'the wrapped hardware plugin (every parameter not faulty.* or fault.* is its)',
        default='fjr/Mock',
    ),
    ParamSpec(
        'fault.joint',
        'string',
        "the joint the per-joint faults hit ('' = every joint)",
        default='',
    ),
    ParamSpec(
        'fault.block_s',
        'double',
        'how long a blocking call blocks [s] (< 0: until Faulty.release)',
        default=1.0,
    ),
    ParamSpec(
        'fault.glitch_rad',
        'double',
        'the angles of a glitched sample [rad] (finite)',
        default=1e308,
    ),
    _READ_ERROR_AT,
    _WRITE_ERROR_AT,
    ParamSpec(
        'fault.read_block_at', 'int', _AT + 'read blocks for fault.block_s', default=-1, min=-1
    ),
    ParamSpec(
        'fault.write_block_at', 'int', _AT + 'write blocks for fault.block_s', default=-1, min=-1
    ),
    _NAN_AT,
    ParamSpec(
        'fault.frozen_at',
        'int',
        'from the k-th read on, fault.joint repeats the measurements of read k (-1: never)',
        default=-1,
        min=-1,
    ),
    ParamSpec(
        'fault.past_at',
        'int',
        _AT + 'sample carries the stamp of the one before',
        default=-1,
        min=-1,
    ),
    ParamSpec(
        'fault.glitch_at',
        'int',
        _AT + 'sample has angles fault.glitch_rad on fault.joint',
        default=-1,
        min=-1,
    ),
]
