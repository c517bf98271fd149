"""Small rclpy helpers shared by every fjr node: QoS, message classes and raw CDR stamps.

Importing this module imports rclpy and the standard message packages; the rest of
:mod:`fjr_msgs_py` stays ROS-free.
"""

from __future__ import annotations

import array
from collections.abc import Sequence
import importlib
import struct
from typing import Any

import builtin_interfaces.msg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
import rosgraph_msgs.msg
import sensor_msgs.msg
import std_msgs.msg

from fjr_msgs_py.contract import QosSpec
from fjr_msgs_py.convert import NS_PER_S, MessageClasses
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard import FINAL_REPORT_ACK_S, FOREIGN_KEY, ForeignPublisher, PublisherGuard


def diagnostic_array(
    stamp: Any,
    name: str,
    level: bytes | int,
    message: str,
    hardware_id: str,
    values: dict[str, Any],
) -> Any:
    """A ``/diagnostics`` message with one status; floats as ``%.9g``, the rest as ``str``.

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
    name, message, hardware_id : str
    level : bytes or int
        ``DiagnosticStatus.OK`` / ``WARN`` / ``ERROR``, or the ROS-free
        :data:`~fjr_msgs_py.contract.OK` / ``WARN`` / ``ERROR``.
    values : dict
        Key -> value of the status.
    """
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    if isinstance(level, int):
        level = bytes((level,))
    st = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id)
    st.values = [
        KeyValue(key=k, value=f'{v:.9g}' if isinstance(v, float) else str(v))
        for k, v in values.items()
    ]
    arr.status = [st]
    return arr


def qos_profile(spec: QosSpec) -> QoSProfile:
    """The rclpy QoS profile of a contract :class:`~fjr_msgs_py.contract.QosSpec`.

    Parameters
    ----------
    spec : QosSpec
        Reliability, KEEP_LAST depth and durability of a contract topic.

    Returns
    -------
    rclpy.qos.QoSProfile
        KEEP_LAST with ``spec.depth``; RELIABLE or BEST_EFFORT; TRANSIENT_LOCAL or VOLATILE.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=(
            ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local else DurabilityPolicy.VOLATILE
        ),
    )


def msg_class(msgtype: str) -> Any:
    """The rclpy message class of a ROS 2 type name.

    Parameters
    ----------
    msgtype : str
        ``'<package>/msg/<Name>'``, e.g. ``'sensor_msgs/msg/JointState'``.

    Returns
    -------
    type
        The generated Python class, e.g. :class:`sensor_msgs.msg.JointState`.

    Raises
    ------
    ValueError
        If the name is malformed or the package or type cannot be imported.
    """
    parts = msgtype.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise ValueError(f'{msgtype!r} is not a message type name <package>/msg/<Name>')
    package, _, name = parts
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'message type {msgtype!r} is not available: {exc}') from exc


def float64_array(values: Sequence[float] | np.ndarray) -> array.array:
    """A float64 sequence as ``array.array('d')``, the type rclpy stores without a copy loop.

    Parameters
    ----------
    values : sequence of float or ndarray
        Any length, including 0.

    Returns
    -------
    array.array
        Typecode ``'d'``.
    """
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).tobytes())


#: rclpy message classes for :mod:`fjr_msgs_py.convert`.
RCLPY_CLASSES = MessageClasses(
    JointState=sensor_msgs.msg.JointState,
    Header=std_msgs.msg.Header,
    Time=builtin_interfaces.msg.Time,
    Clock=rosgraph_msgs.msg.Clock,
    array=float64_array,
)

# CDR encapsulation identifiers with a plain (non-delimited) layout: CDR and XCDR2 PLAIN,
# big (even) and little (odd) endian. For these the first struct member starts at offset 4.
_PLAIN_ENCAPSULATIONS = frozenset({0x00, 0x01, 0x06, 0x07})
_STAMP_LE = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')


def stamp_ns_of_cdr(data: bytes | bytearray | memoryview) -> int | None:
    """Header stamp [ns] of a CDR-serialised message whose first field is a stamp.

    Works for messages that start with a ``builtin_interfaces/Time`` or a
    ``std_msgs/Header`` (JointState, Clock, DiagnosticArray, ...) without deserialising:
    ``int32 sec`` and ``uint32 nanosec`` follow the 4-byte encapsulation header, in the byte
    order given by its second byte.

    Parameters
    ----------
    data : bytes-like
        The serialised message as rclpy delivers it with ``raw=True``.

    Returns
    -------
    int or None
        ``sec * 1e9 + nanosec`` (may be negative for negative ``sec``), or None if the buffer
        is too short or uses an encapsulation this function does not decode.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in _PLAIN_ENCAPSULATIONS:
        return None
    sec, nanosec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * NS_PER_S + nanosec


def report_foreign(
    node: Any,
    found: list[ForeignPublisher],
    policy: str,
    hardware_id: str,
    *,
    prefix: str = '',
    wait: bool = True,
) -> int | None:
    """A consuming node's reaction: an ERROR on ``node.pub_diag`` naming ``found``.

    With ``policy`` ``stop`` the report is waited for when ``wait`` (acknowledged by the
    recorder, up to :data:`FINAL_REPORT_ACK_S`) and ``ExitCode.FOREIGN_PUBLISHER`` returned,
    the node's exit code; with ``warn``, None.
    """
    from diagnostic_msgs.msg import DiagnosticStatus
    import rclpy.duration

    stop = policy == 'stop'
    what = f'{prefix}foreign publisher(s): {PublisherGuard.describe(found)}; ' + (
        'stopped (foreign_publishers = stop)' if stop else 'going on (foreign_publishers = warn)'
    )
    node.pub_diag.publish(
        diagnostic_array(
            node.get_clock().now().to_msg(),
            node.get_name(),
            DiagnosticStatus.ERROR,
            what,
            hardware_id,
            {FOREIGN_KEY: PublisherGuard.describe(node.guard.foreign)},
        )
    )
    if not stop:
        return None
    if wait:
        node.pub_diag.wait_for_all_acked(rclpy.duration.Duration(seconds=FINAL_REPORT_ACK_S))
    return ExitCode.FOREIGN_PUBLISHER
