"""Writing fjr bags: rosbag2 directories with one MCAP file, Jazzy message definitions.

A bag is what ``ros2 bag record -s mcap`` writes (rosbag2 metadata version 9):

* ``<bag>/<bag>.mcap`` -- MCAP profile ``ros2``, written by
  :class:`~fjr_bag.mcap_write.ChunkedMcapWriter` (the bytes the ``mcap`` library's
  public Writer writes): one ``ros2msg`` schema per message type (the definition text of
  rosbags' Jazzy typestore), one ``cdr`` channel per topic whose ``offered_qos_profiles``
  user data is the YAML of its QoS, uncompressed chunks of :data:`MCAP_CHUNK_BYTES`, message
  indexes, a summary, and the ``rosbag2`` metadata record (``serialized_metadata``);
* ``<bag>/metadata.yaml`` -- :func:`bag_metadata`, written when the bag is closed.

Until a chunk is full its messages are held in memory; a process killed before
:meth:`BagWriter.close` leaves an MCAP file of whole chunks without summary and without
``metadata.yaml``, which :func:`fjr_bag.bag_recover.recover_mcap` reads.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, Iterable

from mcap.writer import LIBRARY_IDENTIFIER
import numpy as np
from rosbags.typesys import Stores, get_typestore
import yaml

from fjr_bag.errors import BagError
from fjr_bag.mcap_write import ChunkedMcapWriter
from fjr_msgs_py.contract import (
    JOINT_STATES,
    ROBOT_DESCRIPTION,
    RUN_INFO,
    STRING_TYPE,
    TF,
    QosSpec,
    TopicSpec,
    command_topic,
    contract_topics,
    controller_state_topic,
)
from fjr_msgs_py.convert import MessageClasses

if TYPE_CHECKING:
    from fjr_msgs_py.cdr import ContractEncoder
    from fjr_msgs_py.loop_record import LoopBlock

#: The message definitions (and the rosbags message classes) of ROS 2 Jazzy.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

ROSBAGS_CLASSES = MessageClasses(
    JointState=TYPESTORE.types['sensor_msgs/msg/JointState'],
    Header=TYPESTORE.types['std_msgs/msg/Header'],
    Time=TYPESTORE.types['builtin_interfaces/msg/Time'],
    Clock=TYPESTORE.types['rosgraph_msgs/msg/Clock'],
    array=lambda s: np.asarray(s, dtype=np.float64),
)

#: rosbag2 metadata version written (Jazzy's).
BAG_VERSION = 9
#: The ROS distribution recorded in ``metadata.yaml`` (the message definitions' origin).
ROS_DISTRO = 'jazzy'
#: The MCAP writer closes a chunk once it holds more than this many bytes of records; a
#: process killed before :meth:`BagWriter.close` loses at most the chunk being filled.
MCAP_CHUNK_BYTES = 2**20
#: The MCAP header's ``library`` field.
LIBRARY = f'fjr ({LIBRARY_IDENTIFIER})'
#: QoS durations "infinite" as rosbag2 stores them: ``{sec: 2**31 - 1, nsec: 2**32 - 1}``.
_INFINITE = {'sec': 2147483647, 'nsec': 4294967295}


def qos_profile(spec: QosSpec) -> dict[str, Any]:
    """The offered QoS profile of a contract topic, as rosbag2 (metadata v9) stores it.

    Parameters
    ----------
    spec : QosSpec

    Returns
    -------
    dict
        ``history``, ``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``
        (``{sec, nsec}``, infinite), ``liveliness``, ``liveliness_lease_duration`` and
        ``avoid_ros_namespace_conventions``; policy values in rosbag2's lower-case names.
    """
    return {
        'history': 'keep_last',
        'depth': spec.depth,
        'reliability': 'reliable' if spec.reliable else 'best_effort',
        'durability': 'transient_local' if spec.transient_local else 'volatile',
        'deadline': dict(_INFINITE),
        'lifespan': dict(_INFINITE),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(_INFINITE),
        'avoid_ros_namespace_conventions': False,
    }


def _yaml(data: Any) -> str:
    """Block-style YAML with sorted keys (deterministic)."""
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=True)


def bag_metadata(
    file_name: str, topics: list[TopicSpec], counts: dict[str, int], start_ns: int, end_ns: int
) -> dict[str, Any]:
    """The content of a bag's ``metadata.yaml`` (rosbag2 version 9, MCAP storage).

    Parameters
    ----------
    file_name : str
        The MCAP file, relative to the bag directory.
    topics : list of TopicSpec
        Every topic of the bag, in channel order.
    counts : dict
        Messages written per topic.
    start_ns, end_ns : int
        Log times [ns] of the earliest and the latest message (ignored when no message was
        written: the bag then starts at 0 and lasts 0 ns).

    Returns
    -------
    dict
        ``{'rosbag2_bagfile_information': {...}}`` with ``version``, ``storage_identifier``,
        ``relative_file_paths``, ``duration`` and ``starting_time`` [ns], ``message_count``,
        ``topics_with_message_count`` (name, type, ``cdr``, offered QoS profiles, RIHS01 type
        hash), the (empty) compression fields, ``files``, ``custom_data`` and ``ros_distro``.
    """
    total = sum(counts.values())
    start = start_ns if total else 0
    duration = max(0, end_ns - start_ns) if total else 0

    def span() -> dict[str, Any]:  # new dicts each time: YAML without anchors and aliases
        return {
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration},
        }

    return {
        'rosbag2_bagfile_information': {
            'version': BAG_VERSION,
            'storage_identifier': 'mcap',
            'relative_file_paths': [file_name],
            **span(),
            'message_count': total,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.msgtype,
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': [qos_profile(t.qos)],
                        'type_description_hash': TYPESTORE.hash_rihs01(t.msgtype),
                    },
                    'message_count': counts[t.name],
                }
                for t in topics
            ],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': file_name, **span(), 'message_count': total}],
            'custom_data': None,
            'ros_distro': ROS_DISTRO,
        }
    }


def write_metadata(bag_dir: Path, metadata: dict[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically (a temporary file renamed into place)."""
    tmp = bag_dir / 'metadata.yaml.tmp'
    tmp.write_text(_yaml(metadata), encoding='utf-8')
    tmp.replace(bag_dir / 'metadata.yaml')


class BagWriter:
    """Writes the contract topics of one run into a new rosbag2 directory (MCAP storage).

    Parameters
    ----------
    path : Path
        Bag directory to create (must not exist); the MCAP file is ``path / (path.name +
        '.mcap')``.
    joint_names : iterable of str
        The arm's joints: the bag has a channel for every topic of
        :func:`~fjr_msgs_py.contract.contract_topics` of them.
    chunk_size : int, optional
        MCAP chunk size [bytes]: messages reach the file a chunk at a time, so a smaller
        chunk loses less on a hard kill (and indexes more).

    Raises
    ------
    BagError
        If ``path`` exists already.

    Notes
    -----
    Every message's log and publish time are its header stamp [ns]; the sequence number is 0.
    The bytes of a bag depend only on what is written, in which order (no wall-clock time):
    two runs that write the same messages write the same bag. Use as a context manager;
    :meth:`close` finalises the bag (MCAP summary, then ``metadata.yaml``).
    """

    def __init__(
        self, path: Path, joint_names: Iterable[str], chunk_size: int = MCAP_CHUNK_BYTES
    ) -> None:
        self.path = Path(path)
        self._specs = contract_topics(list(joint_names))
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagError(f'{self.path} exists already; choose a new --out directory') from None
        self._file: BinaryIO | None = (self.path / f'{self.path.name}.mcap').open('xb')
        self._mcap = ChunkedMcapWriter(self._file, chunk_size)
        self._mcap.start(profile='ros2', library=LIBRARY)
        schemas: dict[str, int] = {}
        self._ids: dict[str, int] = {}
        self._types = {spec.name: spec.msgtype for spec in self._specs}
        for spec in self._specs:
            if spec.msgtype not in schemas:
                msgdef, _ = TYPESTORE.generate_msgdef(spec.msgtype, ros_version=2)
                schemas[spec.msgtype] = self._mcap.register_schema(
                    spec.msgtype, 'ros2msg', msgdef.encode()
                )
            self._ids[spec.name] = self._mcap.register_channel(
                spec.name,
                'cdr',
                schemas[spec.msgtype],
                {'offered_qos_profiles': _yaml([qos_profile(spec.qos)]).strip()},
            )
        self.counts: dict[str, int] = {name: 0 for name in self._ids}

    @property
    def topics(self) -> list[str]:
        """Topics this bag records."""
        return list(self._ids)

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialise a rosbags message (of the topic's type) and write it at ``stamp_ns``."""
        self.write_raw(topic, stamp_ns, TYPESTORE.serialize_cdr(msg, self._types[topic]))

    def write_raw(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write an already CDR-serialised message (as rclpy delivers it with ``raw=True``)."""
        self.write_step(stamp_ns, ((topic, data),))

    def write_step(self, stamp_ns: int, items: Iterable[tuple[str, bytes | memoryview]]) -> None:
        """Write CDR messages that share one stamp [ns] (one control step), in order.

        Parameters
        ----------
        stamp_ns : int
            Log (and publish) time of every message [ns].
        items : iterable of (str, bytes)
            ``(topic, CDR)`` pairs; every topic must be one of :attr:`topics`.
        """
        add, ids, counts = self._mcap.add_message, self._ids, self.counts
        for topic, data in items:
            add(ids[topic], stamp_ns, data)
            counts[topic] += 1

    def write_run_info(self, stamp_ns: int, info: dict[str, Any]) -> None:
        """Record the run description (JSON in a std_msgs/String) on ``/fjr/run_info``."""
        msg = TYPESTORE.types[STRING_TYPE](data=json.dumps(info, sort_keys=True))
        self.write(RUN_INFO, stamp_ns, msg)

    def close(self) -> None:
        """Finalise the bag (idempotent): last chunk, summary, then ``metadata.yaml``."""
        if self._file is None:
            return
        self._mcap.close_chunk()  # the last chunk, before the metadata record
        start_ns, end_ns = self._mcap.message_span()
        metadata = bag_metadata(
            f'{self.path.name}.mcap', self._specs, self.counts, start_ns, end_ns
        )
        self._mcap.add_metadata(
            'rosbag2',
            {'serialized_metadata': _yaml(metadata['rosbag2_bagfile_information']).strip()},
        )
        self._mcap.finish()
        self._file.close()
        self._file = None
        write_metadata(self.path, metadata)

    def abandon(self) -> None:
        """Close the file without finalising the bag (after a write error, e.g. a full disk).

        What reached the disk stays as it is -- whole chunks, perhaps the start of one, no
        summary and no ``metadata.yaml`` -- for :func:`fjr_bag.bag_read.read_run` and
        ``fjr bag recover``. Idempotent; a further error while closing is ignored.
        """
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()  # flushes what it can; the descriptor is closed either way
            except OSError:
                pass

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BagExtras:
    """What every fjr bag carries for ROS tools: ``/robot_description`` and ``/tf``.

    Parameters
    ----------
    params : PlantParams
        The arm (its URDF and link frames).
    period_ns : int
        Sample period [ns]; ``/tf`` goes with every :func:`~fjr_msgs_py.contract.tf_every`-th
        sample (k counted from the run's first sample).
    """

    def __init__(self, params: Any, period_ns: int) -> None:
        from fjr_bag.tf import TfEncoder
        from fjr_msgs_py.contract import tf_every

        self.params = params
        self.every = tf_every(period_ns)
        self._tf = TfEncoder(params, TYPESTORE)

    def write_description(self, bag: BagWriter, stamp_ns: int = 0) -> None:
        """``/robot_description`` (the URDF) once, at ``stamp_ns`` [ns]."""
        from fjr_robot.urdf import to_urdf

        bag.write(
            ROBOT_DESCRIPTION, stamp_ns, TYPESTORE.types[STRING_TYPE](data=to_urdf(self.params))
        )

    def tf(self, k: int, stamp_ns: int, theta: Any) -> list[tuple[str, bytes]]:
        """``[(/tf, CDR)]`` for sample k when it is a /tf sample, else ``[]``.

        ``theta`` holds the joint angles [rad], shape (n,).
        """
        if k % self.every:
            return []
        return [(TF, self._tf.encode(stamp_ns, [float(v) for v in theta]))]


def loop_topics(joint_names: Iterable[str]) -> list[str]:
    """The topics :func:`write_loop_block` writes: the loop's own data, and ``/tf``."""
    names = list(joint_names)
    return [
        JOINT_STATES,
        *(command_topic(j) for j in names),
        *(controller_state_topic(j) for j in names),
        TF,
    ]


def write_loop_block(
    bag: BagWriter, enc: ContractEncoder, block: LoopBlock, extras: BagExtras | None = None
) -> None:
    """Write a block of control steps as the loop's messages, encoded vectorised.

    Per step, in this order (what every fjr loop writes, byte for byte): ``/joint_states``,
    then each joint's ``/<joint>/voltage_command`` and ``/<joint>/controller_state`` (where
    the block has them), then ``/tf`` when ``extras`` says it is a /tf sample.

    Parameters
    ----------
    bag : BagWriter
    enc : ContractEncoder
        Of the run's joints and :data:`fjr_msgs_py.loop_record.STATE_FIELDS`.
    block : LoopBlock
    extras : BagExtras, optional
        Writes ``/tf`` (sample index ``block.k0 + i``); None: no /tf.
    """
    names = enc.names
    n = len(names)
    stamps = block.stamps_ns
    states = enc.states(stamps, block.x, block.joint_torque)
    per_joint = []
    for i, j in enumerate(names):
        cmds = enc.commands(j, stamps, block.v[:, i])
        rows = np.flatnonzero(block.stated[:, i])
        cs = dict(
            zip(rows.tolist(), enc.controller_states(j, stamps[rows], block.state[rows, i, :]))
        )
        per_joint.append(
            (command_topic(j), cmds, block.commanded[:, i].tolist(), controller_state_topic(j), cs)
        )
    for r in range(len(block)):
        msgs = [(JOINT_STATES, states[r].tobytes())]
        for cmd_topic, cmds, commanded, cs_topic, cs in per_joint:
            if commanded[r]:
                msgs.append((cmd_topic, cmds[r].tobytes()))
            row = cs.get(r)
            if row is not None:
                msgs.append((cs_topic, row.tobytes()))
        stamp = int(stamps[r])
        if extras is not None:
            msgs.extend(extras.tf(block.k0 + r, stamp, block.x[r, :n]))
        bag.write_step(stamp, msgs)
