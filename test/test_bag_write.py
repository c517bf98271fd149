"""The bag writer against public oracles: the ``mcap`` library's Writer and rosbags' Writer.

``ChunkedMcapWriter`` must write the very bytes ``mcap.writer.Writer`` writes for the same
calls; ``BagWriter``'s bags must read back (rosbags ``AnyReader``, ``mcap`` reader,
``recover_mcap``) as the bag rosbags' public ``Writer`` writes from the same messages, with the
same ``metadata.yaml`` but for ``ros_distro``; and a bag's bytes depend on its messages only.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
import yaml

from fjr_bag.bag_recover import recover_mcap
from fjr_bag.bag_write import ROS_DISTRO, TYPESTORE, BagWriter
from fjr_bag.errors import BagError
from fjr_bag.mcap_write import ChunkedMcapWriter
from fjr_msgs_py.cdr import encode_joint_state
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    JOINT_STATES,
    REFERENCE,
    RUN_INFO,
    QosSpec,
    contract_topics,
    state_names,
)
from fjr_msgs_py.reference import encode_window, grid_window

JOINTS = ['joint1', 'joint2', 'joint3']

# rosbags' message-definition parser imports lark, which imports deprecated stdlib modules.
pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning:lark.*')


# -- ChunkedMcapWriter == mcap.writer.Writer ---------------------------------------------------


def _write_mcap(
    ours: bool, chunk_size: int, messages: list[tuple[int, int, bytes]], metadata: bool
) -> bytes:
    """The file written by ours or by mcap's Writer: 2 schemas, 4 channels, the messages."""
    out = io.BytesIO()
    w: Any = (
        ChunkedMcapWriter(out, chunk_size)
        if ours
        else Writer(out, chunk_size=chunk_size, compression=CompressionType.NONE)
    )
    w.start('ros2', 'test')
    a = w.register_schema('a/msg/A', 'ros2msg', b'int32 a')
    b = w.register_schema('b/msg/B', 'ros2msg', b'float64 b')
    for topic, schema in (('/a', a), ('/b', b), ('/c', a), ('/silent', b)):
        w.register_channel(topic, 'cdr', schema, {'offered_qos_profiles': f'- {topic}'})
    for cid, stamp, data in messages:
        if ours:
            w.add_message(cid, stamp, data)
        else:
            w.add_message(cid, stamp, data, stamp)
    if metadata:
        w.close_chunk() if ours else w.flush()
        w.add_metadata('rosbag2', {'serialized_metadata': 'version: 9'})
    w.finish()
    return out.getvalue()


@settings(max_examples=40, deadline=None)
@given(
    messages=st.lists(
        st.tuples(st.integers(1, 3), st.integers(0, 2**63 - 1), st.binary(max_size=300)),
        max_size=60,
    ),
    chunk_size=st.sampled_from([1, 200, 1000, 2**20]),
    metadata=st.booleans(),
)
def test_chunked_writer_writes_the_bytes_of_mcaps_writer(
    messages: list[tuple[int, int, bytes]], chunk_size: int, metadata: bool
) -> None:
    assert _write_mcap(True, chunk_size, messages, metadata) == _write_mcap(
        False, chunk_size, messages, metadata
    )


def test_chunked_writer_many_chunks() -> None:
    rng = np.random.default_rng(3)
    messages = [
        (
            int(rng.integers(1, 4)),
            int(rng.integers(0, 10**9)),
            rng.bytes(int(rng.integers(0, 2000))),
        )
        for _ in range(3000)
    ]
    ours = _write_mcap(True, 2**16, messages, True)
    assert ours == _write_mcap(False, 2**16, messages, True)
    summary = make_reader(io.BytesIO(ours)).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 20


# -- BagWriter: its bag reads back as rosbags' Writer's bag -----------------------------------


def _rosbags_qos(spec: QosSpec) -> Qos:
    inf = QosTime(sec=2147483647, nsec=4294967295)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=spec.depth,
        reliability=(QosReliability.RELIABLE if spec.reliable else QosReliability.BEST_EFFORT),
        durability=(
            QosDurability.TRANSIENT_LOCAL if spec.transient_local else QosDurability.VOLATILE
        ),
        deadline=inf,
        lifespan=inf,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=inf,
        avoid_ros_namespace_conventions=False,
    )


def _messages(steps: int) -> list[tuple[int, list[tuple[str, bytes]]]]:
    """``(stamp, [(topic, CDR)])`` per step: samples, a command, controller states, windows."""
    rng = np.random.default_rng(7)
    info = TYPESTORE.serialize_cdr(
        TYPESTORE.types['std_msgs/msg/String'](data='{}'), 'std_msgs/msg/String'
    )
    out: list[tuple[int, list[tuple[str, bytes]]]] = [(0, [(RUN_INFO, info)])]
    for k in range(steps):
        ns = k * 1_000_000
        step = [
            (
                JOINT_STATES,
                encode_joint_state(
                    ns,
                    state_names(JOINTS),
                    rng.normal(size=6),
                    rng.normal(size=6),
                    rng.normal(size=6),
                ),
            ),
            ('/joint2/voltage_command', encode_joint_state(ns, ['joint2'], effort=[float(k)])),
        ]
        if k % 10 == 0:
            step.append(
                (
                    '/joint3/controller_state',
                    encode_joint_state(
                        ns,
                        [f'joint3/{f}' for f, _ in CONTROLLER_STATE_FIELDS],
                        rng.normal(size=len(CONTROLLER_STATE_FIELDS)),
                    ),
                )
            )
        out.append((ns, step))
        if k % 5000 == 0:
            out.append(
                (
                    0,
                    [
                        (
                            REFERENCE,
                            encode_window(
                                grid_window(
                                    0,
                                    JOINTS,
                                    k,
                                    1_000_000,
                                    rng.normal(size=(501, 3)),
                                    rng.normal(size=(501, 3)),
                                )
                            ),
                        )
                    ],
                )
            )
    return out


def _read_back(bag: Path) -> tuple[list[tuple[Any, ...]], list[tuple[str, int, bytes]]]:
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        conns = [
            (
                c.topic,
                c.msgtype,
                c.digest,
                c.msgdef,
                c.msgcount,
                c.ext.serialization_format,
                c.ext.offered_qos_profiles,
            )
            for c in reader.connections
        ]
        msgs = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    return conns, msgs


def _metadata(bag: Path) -> dict[str, Any]:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The same messages (12 000 steps: several chunks) by BagWriter and by rosbags."""
    root = tmp_path_factory.mktemp('bags')
    steps = _messages(12_000)
    with BagWriter(root / 'ours' / 'bag', JOINTS) as ours:
        for stamp, items in steps:
            ours.write_step(stamp, items)
    theirs = RosbagsWriter(root / 'theirs' / 'bag', version=9, storage_plugin=StoragePlugin.MCAP)
    theirs.open()
    conns = {
        s.name: theirs.add_connection(
            s.name, s.msgtype, typestore=TYPESTORE, offered_qos_profiles=[_rosbags_qos(s.qos)]
        )
        for s in contract_topics(JOINTS)
    }
    for stamp, items in steps:
        for topic, data in items:
            theirs.write(conns[topic], stamp, data)
    theirs.close()
    return root / 'ours' / 'bag', root / 'theirs' / 'bag'


def test_bag_reads_back_as_rosbags_writers_bag(bags: tuple[Path, Path]) -> None:
    ours, theirs = bags
    assert _read_back(ours) == _read_back(theirs)


def test_metadata_is_rosbags_writers_but_for_the_distro(bags: tuple[Path, Path]) -> None:
    ours, theirs = (_metadata(b) for b in bags)
    assert ours.pop('ros_distro') == ROS_DISTRO == 'jazzy'
    assert theirs.pop('ros_distro') == 'rosbags'
    assert ours == theirs
    assert ours['version'] == 9 and ours['storage_identifier'] == 'mcap'


def test_mcap_file_carries_the_metadata_and_qos(bags: tuple[Path, Path]) -> None:
    ours = bags[0]
    with (ours / 'bag.mcap').open('rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        [record] = list(reader.iter_metadata())
        summary = reader.get_summary()
    assert header.profile == 'ros2' and header.library.startswith('fjr (mcap-python/')
    assert record.name == 'rosbag2'
    assert yaml.safe_load(record.metadata['serialized_metadata']) == _metadata(ours)
    assert summary is not None and len(summary.chunk_indexes) >= 3
    qos = {
        t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
        for t in _metadata(ours)['topics_with_message_count']
    }
    for ch in summary.channels.values():
        assert yaml.safe_load(ch.metadata['offered_qos_profiles']) == qos[ch.topic]
    rec = recover_mcap(ours / 'bag.mcap')  # complete: every message, by the scan alone
    assert rec.complete and len(rec.messages) == summary.statistics.message_count


def test_bag_bytes_depend_on_the_messages_only(tmp_path: Path) -> None:
    """Per message or per step: the same bytes (so the compiled and the step loop's bags can
    be compared byte for byte)."""
    steps = _messages(3000)
    for way in ('raw', 'step'):
        with BagWriter(tmp_path / way / 'bag', JOINTS, chunk_size=2**16) as w:
            for stamp, items in steps:
                if way == 'raw':
                    for topic, data in items:
                        w.write_raw(topic, stamp, data)
                else:
                    w.write_step(stamp, items)
    for name in ('bag.mcap', 'metadata.yaml'):
        raw, step = ((tmp_path / way / 'bag' / name).read_bytes() for way in ('raw', 'step'))
        assert raw == step, name


def test_empty_bag_and_existing_path(tmp_path: Path) -> None:
    with BagWriter(tmp_path / 'empty', JOINTS) as w:
        w.write_step(10**9, [])  # no message: no time span
    meta = _metadata(tmp_path / 'empty')
    assert meta['message_count'] == 0 and meta['duration'] == {'nanoseconds': 0}
    assert meta['starting_time'] == {'nanoseconds_since_epoch': 0}
    conns, msgs = _read_back(tmp_path / 'empty')
    assert msgs == [] and len(conns) == len(contract_topics(JOINTS))
    w.close()  # idempotent
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'empty', JOINTS)
