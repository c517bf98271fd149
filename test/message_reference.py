"""The topic contract built through message classes (rclpy's or rosbags'): a reference.

Test support: the nodes and the simulator write and read the contract with the raw CDR codec
of :mod:`fjr_msgs_py.cdr`; these builders make the same messages field by field through the
message classes, so the tests can check the codec against rclpy's and rosbags' serialisers.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from fjr_msgs_py.contract import CONTROLLER_STATE_FIELDS
from fjr_msgs_py.convert import MessageClasses, make_time
from fjr_msgs_py.errors import ContractError


def make_joint_state(
    classes: MessageClasses,
    stamp_ns: int,
    names: Sequence[str],
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> Any:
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
        name=list(names),
        position=classes.array(position),
        velocity=classes.array(velocity),
        effort=classes.array(effort),
    )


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


def read_joint_state(
    msg: Any, names: Sequence[str], fields: Sequence[str], topic: str = 'JointState'
) -> tuple[np.ndarray, ...]:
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


def plant_messages(
    classes: MessageClasses, stamp_ns: int, names: Sequence[str], sample: Any
) -> list[tuple[str, Any]]:
    """``(topic, message)`` pairs the plant publishes for one sample: one ``/joint_states``.

    Parameters
    ----------
    sample : object
        With arrays (n,) ``theta``, ``theta_dot``, ``joint_torque``, ``theta_m``,
        ``theta_m_dot``, ``current`` (a ``fjr_hardware.interface.JointSample``).
    """
    from fjr_msgs_py.contract import JOINT_STATES, state_names

    cat = np.concatenate
    return [
        (
            JOINT_STATES,
            make_joint_state(
                classes,
                stamp_ns,
                state_names(list(names)),
                cat([sample.theta, sample.theta_m]),
                cat([sample.theta_dot, sample.theta_m_dot]),
                cat([sample.joint_torque, sample.current]),
            ),
        )
    ]


def command_message(classes: MessageClasses, stamp_ns: int, joint: str, v: float) -> Any:
    """``/<joint>/voltage_command``: the voltage [V] in effort."""
    return make_joint_state(classes, stamp_ns, [joint], effort=[v])


def controller_state_message(classes: MessageClasses, stamp_ns: int, joint: str, out: Any) -> Any:
    """``/<joint>/controller_state`` from a ``LawOutput``-like object."""
    return make_joint_state(
        classes, stamp_ns, controller_state_names(joint), position=controller_state_values(out)
    )
