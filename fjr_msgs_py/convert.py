"""Stamps and periods of the contract, and message classes of rclpy and rosbags alike.

Stamps are integer nanoseconds on the control grid (``period_ns``); :class:`MessageClasses`
names one library's message classes so code that builds a message (a diagnostics stamp) works
with rclpy's and rosbags' classes. The contract's messages themselves are written and read by
the raw CDR codec of :mod:`fjr_msgs_py.cdr` (tests check it against the message classes:
``test/message_reference.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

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
