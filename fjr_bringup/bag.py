"""rosbag2 (MCAP, Jazzy typestore) writing and reading of the topic contract with rosbags."""

from __future__ import annotations

from dataclasses import dataclass, field
import json
from pathlib import Path
from typing import Any, Iterable

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from fjr_bringup.errors import BagError
from fjr_msgs_py.contract import (CONTROLLER_STATE_FIELDS, JOINT_STATES, MOTOR_CURRENTS,
                                  MOTOR_STATES, QosSpec, REFERENCE, RUN_INFO, STRING_TYPE,
                                  command_topic, contract_topics, controller_state_topic)
from fjr_msgs_py.convert import MessageClasses, NS_PER_S, stamp_to_ns

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

ROSBAGS_CLASSES = MessageClasses(
    JointState=TYPESTORE.types['sensor_msgs/msg/JointState'],
    Header=TYPESTORE.types['std_msgs/msg/Header'],
    Time=TYPESTORE.types['builtin_interfaces/msg/Time'],
    Clock=TYPESTORE.types['rosgraph_msgs/msg/Clock'],
    array=lambda s: np.asarray(s, dtype=np.float64),
)

_INF = QosTime(sec=2147483647, nsec=4294967295)


def rosbags_qos(spec: QosSpec) -> Qos:
    """The offered QoS profile stored in the bag's metadata for a contract topic."""
    return Qos(
        history=QosHistory.KEEP_LAST, depth=spec.depth,
        reliability=QosReliability.RELIABLE if spec.reliable else QosReliability.BEST_EFFORT,
        durability=(QosDurability.TRANSIENT_LOCAL if spec.transient_local
                    else QosDurability.VOLATILE),
        deadline=_INF, lifespan=_INF, liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INF, avoid_ros_namespace_conventions=False)


class BagWriter:
    """Writes the contract topics of one run into a new rosbag2 directory (MCAP storage).

    Parameters
    ----------
    path : Path
        Bag directory to create (must not exist).
    joint_names : sequence of str
    chunk_size : int, optional
        MCAP chunk size [bytes]; a smaller chunk loses less on a hard kill.

    Use as a context manager; :meth:`close` finalises the bag (summary and metadata).
    """

    def __init__(self, path: Path, joint_names: Iterable[str]) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; choose a new --out directory')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        for spec in contract_topics(list(joint_names)):
            self._conns[spec.name] = self._writer.add_connection(
                spec.name, spec.msgtype, typestore=TYPESTORE,
                offered_qos_profiles=[rosbags_qos(spec.qos)])
            self._types[spec.name] = spec.msgtype
        self.counts: dict[str, int] = {name: 0 for name in self._conns}

    @property
    def topics(self) -> list[str]:
        """Topics this bag records."""
        return list(self._conns)

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialise a rosbags message and write it with log time ``stamp_ns``."""
        self.write_raw(topic, stamp_ns, TYPESTORE.serialize_cdr(msg, self._types[topic]))

    def write_raw(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write an already CDR-serialised message (as rclpy delivers it with ``raw=True``)."""
        self._writer.write(self._conns[topic], stamp_ns, data)
        self.counts[topic] += 1

    def write_run_info(self, stamp_ns: int, info: dict[str, Any]) -> None:
        """Record the run description (JSON in a std_msgs/String) on ``/fjr/run_info``."""
        msg = TYPESTORE.types[STRING_TYPE](data=json.dumps(info, sort_keys=True))
        self.write(RUN_INFO, stamp_ns, msg)

    def close(self) -> None:
        """Finalise the bag (idempotent)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Run:
    """Arrays of one recorded run, indexed by control step. Shapes: (N,) or (N, n).

    ``t`` holds the stamps [s] of the plant samples; command arrays hold one entry per
    recorded command (their own stamps in ``t_cmd``).
    """

    path: Path
    info: dict[str, Any]
    joint_names: list[str]
    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    joint_torque: np.ndarray
    theta_m: np.ndarray
    theta_m_dot: np.ndarray
    motor_torque: np.ndarray
    current: np.ndarray
    t_ref: np.ndarray
    theta_d: np.ndarray
    theta_d_dot: np.ndarray
    t_cmd: np.ndarray
    voltage: np.ndarray
    controller_state: dict[str, np.ndarray] = field(default_factory=dict)
    diagnostics: list[dict[str, Any]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)


def _stack_by_stamp(rows: dict[int, Any], what: str) -> tuple[np.ndarray, np.ndarray]:
    if not rows:
        return np.zeros(0), np.zeros((0, 0))
    stamps = np.array(sorted(rows), dtype=np.int64)
    return stamps / NS_PER_S, np.array([rows[s] for s in stamps], dtype=float)


def read_run(path: Path) -> Run:
    """Read a bag written by the simulator or the recorder into a :class:`Run`.

    Messages are keyed by their header stamp; a message repeated with the same stamp (a
    retransmission) is kept once.

    Raises
    ------
    BagError
        If the bag cannot be opened or lacks ``/fjr/run_info`` or ``/joint_states``.
    """
    path = Path(path)
    try:
        reader = AnyReader([path], default_typestore=TYPESTORE)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types
        raise BagError(f'{path}: not a readable rosbag2 bag: {exc}') from exc
    try:
        return _read(reader, path)
    finally:
        reader.close()


def _read(reader: AnyReader, path: Path) -> Run:
    info: dict[str, Any] = {}
    for conn, _, raw in reader.messages([c for c in reader.connections
                                         if c.topic == RUN_INFO]):
        info = json.loads(reader.deserialize(raw, conn.msgtype).data)
    if not info:
        raise BagError(f'{path}: no {RUN_INFO} message; not an fjr run')
    names = list(info['joint_names'])
    n = len(names)
    plant: dict[str, dict[int, Any]] = {JOINT_STATES: {}, MOTOR_STATES: {}, MOTOR_CURRENTS: {},
                                        REFERENCE: {}}
    cmds: dict[str, dict[int, float]] = {j: {} for j in names}
    cstate: dict[str, dict[int, Any]] = {j: {} for j in names}
    cmd_topics = {command_topic(j): j for j in names}
    cs_topics = {controller_state_topic(j): j for j in names}
    diags: list[dict[str, Any]] = []
    counts: dict[str, int] = {}
    for conn, _, raw in reader.messages():
        topic = conn.topic
        counts[topic] = counts.get(topic, 0) + 1
        if topic not in plant and topic not in cmd_topics and topic not in cs_topics \
                and topic != '/diagnostics':
            continue
        msg = reader.deserialize(raw, conn.msgtype)
        if topic == '/diagnostics':
            for st in msg.status:
                diags.append({'t': stamp_to_ns(msg.header.stamp) / NS_PER_S, 'name': st.name,
                              'level': int(st.level), 'message': st.message,
                              'values': {kv.key: kv.value for kv in st.values}})
            continue
        stamp = stamp_to_ns(msg.header.stamp)
        if topic in plant:
            idx = [list(msg.name).index(j) for j in names]
            plant[topic][stamp] = (np.asarray(msg.position)[idx] if len(msg.position) else
                                   np.full(n, np.nan),
                                   np.asarray(msg.velocity)[idx] if len(msg.velocity) else
                                   np.full(n, np.nan),
                                   np.asarray(msg.effort)[idx] if len(msg.effort) else
                                   np.full(n, np.nan))
        elif topic in cmd_topics:
            cmds[cmd_topics[topic]][stamp] = float(msg.effort[0])
        else:
            cstate[cs_topics[topic]][stamp] = np.asarray(msg.position, dtype=float)
    if not plant[JOINT_STATES]:
        raise BagError(f'{path}: no {JOINT_STATES} messages')

    def fields(topic: str) -> tuple[np.ndarray, ...]:
        stamps = sorted(plant[topic])
        if not stamps:
            empty = np.zeros((0, n))
            return np.zeros(0), empty, empty, empty
        arr = np.array([plant[topic][s] for s in stamps])  # (N, 3, n)
        return (np.array(stamps) / NS_PER_S, arr[:, 0], arr[:, 1], arr[:, 2])

    t, th, thd, tau = fields(JOINT_STATES)
    _, thm, thmd, mtau = fields(MOTOR_STATES)
    _, _, _, cur = fields(MOTOR_CURRENTS)
    t_ref, thr, thrd, _ = fields(REFERENCE)
    # Commands: align on the stamps every joint answered.
    common = sorted(set.intersection(*(set(c) for c in cmds.values()))) if names else []
    t_cmd = np.array(common, dtype=float) / NS_PER_S
    volt = np.array([[cmds[j][s] for j in names] for s in common]).reshape(len(common), n)
    cs: dict[str, np.ndarray] = {}
    cs_common = sorted(set.intersection(*(set(c) for c in cstate.values()))) if names else []
    if cs_common:
        arr = np.array([[cstate[j][s] for j in names] for s in cs_common])  # (N, n, F)
        for i, (f, _) in enumerate(CONTROLLER_STATE_FIELDS):
            cs[f] = arr[:, :, i]
        cs['t'] = np.array(cs_common, dtype=float) / NS_PER_S
    return Run(path=path, info=info, joint_names=names, t=t, theta=th, theta_dot=thd,
               joint_torque=tau, theta_m=thm, theta_m_dot=thmd, motor_torque=mtau,
               current=cur, t_ref=t_ref, theta_d=thr, theta_d_dot=thrd, t_cmd=t_cmd,
               voltage=volt, controller_state=cs, diagnostics=diags, counts=counts)
