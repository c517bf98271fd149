"""Conversions between contract messages and arrays, for rclpy and rosbags messages alike.

The functions take the message classes as arguments (a :class:`MessageClasses`), so the very
same code builds ``rclpy`` messages in the nodes and ``rosbags`` messages in the offline
simulator. Both expose the same field names.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Sequence

import numpy as np

from fjr_msgs_py.contract import CONTROLLER_STATE_FIELDS
from fjr_msgs_py.errors import ContractError

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class MessageClasses:
    """The message classes and array factory of one message library.

    Attributes
    ----------
    JointState, Header, Time, Clock : type
        ``sensor_msgs/JointState``, ``std_msgs/Header``, ``builtin_interfaces/Time``,
        ``rosgraph_msgs/Clock``.
    array : callable
        Turns a float sequence into what the library stores in a float64[] field.
    """

    JointState: Any
    Header: Any
    Time: Any
    Clock: Any
    array: Callable[[Sequence[float]], Any]


def period_ns(eps: float) -> int:
    """Control period as an integer number of nanoseconds, ``round(eps * 1e9)``."""
    ns = round(eps * NS_PER_S)
    if ns <= 0:
        raise ContractError(f'control period {eps} s is not a positive number of nanoseconds')
    return ns


#: Lockstep: a stamp more than this many periods ahead of the last one is rejected.
MAX_PERIODS_AHEAD = 1000
#: Real time: a stamp further than this ahead of the receiver's clock is rejected [ns].
MAX_FUTURE_NS = 1_000_000_000


def lockstep_stamp_problem(stamp: int, last: int | None, period: int) -> str:
    """Why a lockstep stamp is unacceptable: off the control grid or too far ahead ('' if fine).

    Parameters
    ----------
    stamp : int
        The message's stamp [ns].
    last : int or None
        The last stamp the receiver accepted [ns] (None before the first).
    period : int
        Control period [ns].
    """
    if stamp % period:
        return f'stamp {stamp} ns is not on the {period} ns control grid'
    base = -period if last is None else last
    if stamp > base + MAX_PERIODS_AHEAD * period:
        return f'stamp {stamp} ns is too far ahead of the last one ({last} ns)'
    return ''


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def make_time(classes: MessageClasses, ns: int) -> Any:
    """Integer nanoseconds (>= 0) -> ``builtin_interfaces/Time``."""
    if ns < 0:
        raise ContractError(f'negative stamp {ns} ns')
    return classes.Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def make_joint_state(classes: MessageClasses, stamp_ns: int, names: Sequence[str],
                     position: Sequence[float] = (), velocity: Sequence[float] = (),
                     effort: Sequence[float] = ()) -> Any:
    """Build a ``sensor_msgs/JointState``.

    Parameters
    ----------
    classes : MessageClasses
    stamp_ns : int
        Header stamp [ns].
    names : sequence of str, length n
    position, velocity, effort : sequence of float, length n or 0
        Units depend on the topic (see :mod:`fjr_msgs_py.contract`).
    """
    return classes.JointState(
        header=classes.Header(stamp=make_time(classes, stamp_ns), frame_id=''),
        name=list(names), position=classes.array(position),
        velocity=classes.array(velocity), effort=classes.array(effort))


def make_clock(classes: MessageClasses, stamp_ns: int) -> Any:
    """Build a ``rosgraph_msgs/Clock`` at ``stamp_ns``."""
    return classes.Clock(clock=make_time(classes, stamp_ns))


def _field(msg: Any, field: str, n: int, topic: str) -> np.ndarray:
    values = np.asarray(getattr(msg, field), dtype=float)
    if values.shape != (n,):
        raise ContractError(f'{topic}: {field} has {values.size} values, expected {n}')
    if not np.all(np.isfinite(values)):
        raise ContractError(f'{topic}: {field} contains a non-finite value')
    return values


def read_joint_state(msg: Any, names: Sequence[str], fields: Sequence[str],
                     topic: str = 'JointState') -> tuple[np.ndarray, ...]:
    """Extract named fields of a JointState in the order of ``names``.

    Parameters
    ----------
    msg : sensor_msgs/JointState (rclpy or rosbags)
    names : sequence of str
        The joints wanted, in the order wanted; the message may list them in any order and
        may carry more joints.
    fields : sequence of {'position', 'velocity', 'effort'}
    topic : str
        Used in error messages.

    Returns
    -------
    tuple of ndarray, each shape (len(names),)

    Raises
    ------
    ContractError
        On a duplicate, missing or unknown-length name list, a field of the wrong length or a
        non-finite value.
    """
    msg_names = list(msg.name)
    n = len(msg_names)
    if len(set(msg_names)) != n:
        raise ContractError(f'{topic}: duplicate joint names {msg_names}')
    try:
        idx = [msg_names.index(j) for j in names]
    except ValueError as exc:
        missing = [j for j in names if j not in msg_names]
        raise ContractError(f'{topic}: joint(s) {missing} missing from {msg_names}') from exc
    out = []
    for f in fields:
        out.append(_field(msg, f, n, topic)[idx])
    return tuple(out)


def read_command(msg: Any, joint: str, topic: str = 'voltage_command') -> float:
    """Voltage [V] of a ``/<joint>/voltage_command`` message; validates name and value."""
    if list(msg.name) != [joint]:
        raise ContractError(f'{topic}: expected name [{joint!r}], got {list(msg.name)}')
    (effort,) = read_joint_state(msg, [joint], ['effort'], topic)
    return float(effort[0])


def controller_state_names(joint: str) -> list[str]:
    """Names used in ``/<joint>/controller_state``: ``<joint>/<field>``."""
    return [f'{joint}/{f}' for f, _ in CONTROLLER_STATE_FIELDS]


def controller_state_values(out: Any) -> list[float]:
    """Values of a :class:`fjr_controller.law.LawOutput`-like object, contract order."""
    vals = [float(getattr(out, f)) for f, _ in CONTROLLER_STATE_FIELDS]
    return vals


def is_finite_all(values: Sequence[float]) -> bool:
    """True when every value is finite."""
    return all(math.isfinite(v) for v in values)


# -- the messages of one control step, built the same way by the nodes and the simulator ----

def plant_messages(classes: MessageClasses, stamp_ns: int, names: Sequence[str],
                   sample: Any) -> list[tuple[str, Any]]:
    """``(topic, message)`` pairs the plant publishes for one sample: one ``/joint_states``.

    Parameters
    ----------
    sample : object
        With arrays (n,) ``theta``, ``theta_dot``, ``joint_torque``, ``theta_m``,
        ``theta_m_dot``, ``current`` (a ``fjr_plant.core.PlantSample``).
    """
    from fjr_msgs_py.contract import JOINT_STATES, state_names
    cat = np.concatenate
    return [(JOINT_STATES, make_joint_state(
        classes, stamp_ns, state_names(list(names)), cat([sample.theta, sample.theta_m]),
        cat([sample.theta_dot, sample.theta_m_dot]),
        cat([sample.joint_torque, sample.current])))]


def command_message(classes: MessageClasses, stamp_ns: int, joint: str, v: float) -> Any:
    """``/<joint>/voltage_command``: the voltage [V] in effort."""
    return make_joint_state(classes, stamp_ns, [joint], effort=[v])


def controller_state_message(classes: MessageClasses, stamp_ns: int, joint: str,
                             out: Any) -> Any:
    """``/<joint>/controller_state`` from a ``LawOutput``-like object."""
    return make_joint_state(classes, stamp_ns, controller_state_names(joint),
                            position=controller_state_values(out))
