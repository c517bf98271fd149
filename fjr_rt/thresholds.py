"""Warn / error thresholds on a real-time run's statistics, declared once (ROS-free).

The controller manager and the six-process graph's plant node each own a real-time loop and
judge it at the end with these: the fraction of periods served (every controller answered),
the p99 sample→command latency and the chatter of the worst joint. :data:`THRESHOLD_SPECS`
are the ``thresholds.*`` parameters both nodes declare (one declaration, shared);
:func:`verdict` compares a run's statistics with :class:`Thresholds`. Like
ros2_control's controller manager: a WARN on ``/diagnostics`` and in the last line, or an
ERROR and exit 8 (``ExitCode.THRESHOLDS``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from fjr_msgs_py.chatter import CHATTER_JUMP_V
from fjr_msgs_py.contract import ERROR, OK, WARN
from fjr_msgs_py.exit_codes import ExitCode
from fjr_params.spec import ParamSpec

_LEVEL_TEXT = {'warn': 'WARN', 'error': 'ERROR (and a non-zero exit)'}
#: (key, what, largest value, warn default, error default) of each statistic's thresholds.
_LIMITS = (
    ('served_fraction', 'below this fraction of periods served', 1.0, 0.999, 0.95),
    ('latency_p99_ms', 'above this p99 sample→command latency [ms]', 1e6, 0.5, 1.0),
    (
        'chatter_jumps_per_s',
        'above this many voltage jumps per second on the worst joint',
        1e6,
        5.0,
        50.0,
    ),
)

#: The ``thresholds.*`` parameters (the controller manager's and the real-time plant's).
THRESHOLD_SPECS: list[ParamSpec] = [
    *(
        ParamSpec(
            f'thresholds.{key}.{level}',
            'double',
            f'real time: {_LEVEL_TEXT[level]} {what} (0 = off)',
            default=default,
            min=0.0,
            max=top,
        )
        for key, what, top, warn, error in _LIMITS
        for level, default in (('warn', warn), ('error', error))
    ),
    ParamSpec(
        'thresholds.chatter_jump_v',
        'double',
        'a voltage change above this [V] between consecutive periods is a jump',
        default=CHATTER_JUMP_V,
        min=0.0,
        max=1e6,
    ),
]
#: The declared defaults by (statistic, level).
_DEFAULT = {(k, lvl): d for k, _, _, w, e in _LIMITS for lvl, d in (('warn', w), ('error', e))}
#: The prefix of every threshold parameter.
THRESHOLDS_PREFIX = 'thresholds.'
#: The run-failing (error) thresholds off: a run that is measured, not judged (benches, and
#: functional tests on a machine however loaded).
THRESHOLDS_OFF: dict[str, object] = {f'{THRESHOLDS_PREFIX}{key}.error': 0.0 for key, *_ in _LIMITS}


@dataclass(frozen=True)
class Thresholds:
    """Warn / error thresholds on a real-time run's statistics (0 disables a threshold).

    Attributes
    ----------
    served_fraction_warn, served_fraction_error : float
        Minimum fraction of periods served (every controller answered).
    latency_p99_ms_warn, latency_p99_ms_error : float
        Maximum p99 sample→command latency [ms].
    chatter_warn, chatter_error : float
        Maximum voltage jumps per second of the worst joint.
    """

    served_fraction_warn: float = _DEFAULT['served_fraction', 'warn']
    served_fraction_error: float = _DEFAULT['served_fraction', 'error']
    latency_p99_ms_warn: float = _DEFAULT['latency_p99_ms', 'warn']
    latency_p99_ms_error: float = _DEFAULT['latency_p99_ms', 'error']
    chatter_warn: float = _DEFAULT['chatter_jumps_per_s', 'warn']
    chatter_error: float = _DEFAULT['chatter_jumps_per_s', 'error']

    @classmethod
    def of(cls, t: Any) -> 'Thresholds':
        """The thresholds of a node's typed ``thresholds`` parameter group."""
        return cls(
            t.served_fraction.warn,
            t.served_fraction.error,
            t.latency_p99_ms.warn,
            t.latency_p99_ms.error,
            t.chatter_jumps_per_s.warn,
            t.chatter_jumps_per_s.error,
        )


def verdict(values: Mapping[str, float | int | str], t: Thresholds) -> tuple[int, list[str]]:
    """The level (OK, WARN, ERROR) of a run's statistics and what crossed which threshold.

    ``values``: ``served_fraction``, ``latency.p99_ms`` and ``chatter.jumps_per_s`` (those
    missing are not judged).
    """
    level, said = OK, []
    checks = (
        (
            'served_fraction',
            values.get('served_fraction'),
            t.served_fraction_warn,
            t.served_fraction_error,
            -1,
        ),
        (
            'latency.p99_ms',
            values.get('latency.p99_ms'),
            t.latency_p99_ms_warn,
            t.latency_p99_ms_error,
            1,
        ),
        (
            'chatter.jumps_per_s',
            values.get('chatter.jumps_per_s'),
            t.chatter_warn,
            t.chatter_error,
            1,
        ),
    )
    for key, value, warn, error, sign in checks:
        if value is None:
            continue
        value = float(value)
        for lvl, limit, name in ((ERROR, error, 'error'), (WARN, warn, 'warn')):
            if limit and sign * value > sign * limit:
                said.append(
                    f'{key} = {value:.4g} {"<" if sign < 0 else ">"} {name} threshold {limit:g}'
                )
                level = max(level, lvl)
                break
    return level, said


def ending(
    summary: str, values: Mapping[str, float | int | str], t: Thresholds
) -> tuple[int, str, int]:
    """How a real-time run that reached its end ends: (exit code, last line, level).

    Beyond an error threshold: exit 8 (``ExitCode.THRESHOLDS``), the line naming every
    threshold crossed, the error ones first; else 0, with any warning said.
    """
    level, crossed = verdict(values, t)
    if level == ERROR:
        errors = [c for c in crossed if 'error threshold' in c]
        line = summary + '; statistics beyond the error thresholds: '
        return (
            ExitCode.THRESHOLDS,
            line + '; '.join(errors + [c for c in crossed if c not in errors]),
            ERROR,
        )
    return 0, summary + ''.join('; ' + c for c in crossed), level
