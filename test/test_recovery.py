"""Recovery of bags the recorder could not close (SIGKILL): ``fjr_bag.bag_read.read_run``.

fjr's bag writer (``fjr_bag.bag_write.BagWriter``, its MCAP file by
``fjr_bag.mcap_write.ChunkedMcapWriter``, the bytes of the ``mcap`` library's Writer)
collects messages in an in-memory chunk and writes the chunk to the file only once it holds
more than ``2**20`` bytes (1 MiB, ``bag_write.MCAP_CHUNK_BYTES``); ``close`` writes the last
chunk, the summary and then ``metadata.yaml``. Nothing is flushed per message, and even the
file header stays in Python's write buffer until the first chunk is written. So a SIGKILL
loses every message of the chunk being filled -- at most 1 MiB of message records (31 bytes
of framing + the CDR each), about 1.2 s of a three-joint run at 1 kHz -- plus what the
recorder had not yet taken from DDS; before the first chunk is written it loses everything.

Unit tests cut properly closed bags at many offsets and compare the recovered messages with
an oracle computed from the intact file's MCAP index (the ``mcap`` library); integration tests
SIGKILL a real recorder subprocess. Every wait is a condition with a deadline.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
import json
from pathlib import Path
import shutil
import signal
import struct
import subprocess
import sys
import time
from typing import Any
import warnings

from conftest import RUN_ARRAYS, STREAM_PUBLISHER_EXPECTED, RecorderProcess, StreamGraph, wait_for
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk
from message_reference import controller_state_names, make_joint_state
import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from fjr_bag.bag_read import BagRecoveredWarning, Run, read_run
from fjr_bag.bag_recover import recover_mcap
from fjr_bag.bag_write import TYPESTORE, BagWriter
from fjr_bag.errors import BagError
from fjr_bringup import cli
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    DIAGNOSTICS,
    JOINT_STATES,
    REFERENCE,
    RUN_INFO,
    command_topic,
    contract_topics,
    controller_state_topic,
    state_names,
)
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.reference import encode_window, grid_window
from fjr_report.report import find_bags
from fjr_ros.ros import RCLPY_CLASSES, stamp_ns_of_cdr
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

JOINTS = ['joint1', 'joint2', 'joint3']
STEP_NS = 1_000_000
#: The bag writer closes its in-memory chunk once it holds more than this [bytes].
CHUNK_BYTES = 2**20
#: Bytes an MCAP Message record adds to the CDR: opcode 1 + length 8 + channel 2 + sequence 4
#: + log time 8 + publish time 8.
RECORD_OVERHEAD = 31
#: Wall-clock bounds [s] (each ends at its event; only a loaded machine comes near them).
START_TIMEOUT = 120.0
FLUSH_TIMEOUT = 120.0
STREAM_SPECS = [
    s
    for s in contract_topics(JOINTS)
    if s.live and s.name not in (DIAGNOSTICS, RUN_INFO, '/robot_description')
]
STREAM_TOPICS = [s.name for s in STREAM_SPECS]
CMD_TOPICS = [command_topic(j) for j in JOINTS]
CS_TOPICS = [controller_state_topic(j) for j in JOINTS]
#: The topics of every step: the sample and the commands.
PER_STEP_TOPICS = [JOINT_STATES, *CMD_TOPICS]
#: Controller states go out every CS_EVERY-th step (the controllers' default, and Sim 1's).
CS_EVERY = 10
#: Steps per reference window (Sim 1's 0.5 s at 1 ms); window j holds points j W ... (j+1) W.
WINDOW = 500
#: Motor constants [N m/A] in the recorder's run description.
KM = [0.5, 0.25, 2.0]

# rosbags' message-definition parser imports lark, which imports deprecated stdlib modules.
pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning:lark.*')


def read_recovered(path: Path) -> Run:
    """``read_run`` of an unfinalised bag: must warn that it recovered."""
    with pytest.warns(BagRecoveredWarning, match='recovered an unfinalised bag'):
        run = read_run(path)
    assert run.recovered
    return run


# -- the oracle: where each message record of an intact MCAP file ends -------------------------


@dataclass(frozen=True)
class Extent:
    """One message of an intact MCAP file: the file offset where its record ends."""

    end: int
    topic: str
    log_time: int
    data: bytes


def message_extents(mcap_file: Path) -> list[Extent]:
    """Every message with the file offset of its record's end, in file order.

    Computed from the summary's chunk indexes and the message index records (mcap library)
    and the MCAP record layout, independently of :func:`fjr_bag.bag_recover.recover_mcap`.
    """
    with mcap_file.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None, 'the oracle needs a finalised file'
    topics = {cid: ch.topic for cid, ch in summary.channels.items()}
    chunks: list[Chunk] = []
    indexes: list[list[MessageIndex]] = []
    with mcap_file.open('rb') as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                chunks.append(rec)
                indexes.append([])
            elif isinstance(rec, MessageIndex):
                indexes[-1].append(rec)
    assert len(chunks) == len(summary.chunk_indexes)
    out: list[Extent] = []
    for ci, chunk, idx in zip(summary.chunk_indexes, chunks, indexes):
        assert chunk.compression == ''
        # Chunk record: opcode, length, start, end, uncompressed size, crc, compression, size.
        data_start = ci.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(ci.compression) + 8
        messages = [r for r in breakup_chunk(chunk) if isinstance(r, Message)]
        offsets = sorted(off for mi in idx for _, off in mi.records)
        assert len(offsets) == len(messages)
        for off, msg in zip(offsets, messages):
            end = data_start + off + RECORD_OVERHEAD + len(msg.data)
            out.append(Extent(end, topics[msg.channel_id], msg.log_time, msg.data))
    assert [e.end for e in out] == sorted(e.end for e in out)
    return out


def cut_copy(mcap_file: Path, offset: int, bag_dir: Path) -> Path:
    """A bag directory holding only the first ``offset`` bytes of ``mcap_file``."""
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    bag_dir.mkdir(parents=True)
    with mcap_file.open('rb') as f:
        (bag_dir / f'{bag_dir.name}.mcap').write_bytes(f.read(offset))
    return bag_dir


def recovered_triples(path: Path) -> list[tuple[str, int, bytes]]:
    rec = recover_mcap(path)
    return [(rec.channels[m.channel_id].topic, m.log_time, m.data) for m in rec.messages]


def assert_prefix_of(run: Run, ref: Run) -> None:
    """The recovered ``run`` is what the intact ``ref`` holds up to the truncation.

    Samples, reference and controller states are prefixes. The voltages are zero-order held
    on the sample stamps: a joint whose command of the last recorded samples was cut off
    holds its last recorded command there (``ref`` has every command of every step).
    """
    for name in RUN_ARRAYS:
        if name in ('t_cmd', 'voltage'):
            continue
        got, full = getattr(run, name), getattr(ref, name)
        assert len(got) <= len(full) and np.array_equal(got, full[: len(got)]), name
    assert run.info == ref.info
    n_cmd = [run.counts.get(t, 0) for t in CMD_TOPICS]  # commands: a prefix per joint
    rows = min(len(run.t), max(n_cmd))
    assert np.array_equal(run.t_cmd, ref.t[:rows])
    want = np.zeros((rows, len(JOINTS)))
    for j, n in enumerate(n_cmd):
        if n:
            want[:, j] = ref.voltage[np.minimum(np.arange(rows), n - 1), j]
    assert np.array_equal(run.voltage, want)
    if not ref.controller_state:
        return
    n_cs = min(len(ref.controller_state['t']), *(run.counts.get(t, 0) for t in CS_TOPICS))
    if n_cs == 0:
        assert run.controller_state == {}
        return
    assert run.controller_state.keys() == ref.controller_state.keys()
    for key, full in ref.controller_state.items():
        assert np.array_equal(run.controller_state[key], full[:n_cs]), key


def check_cut(
    mcap_file: Path, extents: list[Extent], ref: Run, offset: int, bag_dir: Path
) -> None:
    """Cut at ``offset``: exactly the messages whose records end by then come back."""
    bag = cut_copy(mcap_file, offset, bag_dir)
    expected = [(e.topic, e.log_time, e.data) for e in extents if e.end <= offset]
    assert recovered_triples(bag / f'{bag.name}.mcap') == expected, offset
    topics = [t for t, _, _ in expected]
    if RUN_INFO not in topics or JOINT_STATES not in topics:
        with pytest.raises(BagError, match='no metadata.yaml'):
            read_run(bag)
        return
    run = read_recovered(bag)
    assert run.messages_read == len(expected)
    assert run.counts == {t: topics.count(t) for t in set(topics)}
    assert_prefix_of(run, ref)


def assert_recovered_copy_is_closed(damaged: Path, out: Path) -> Run:
    """``fjr bag recover``: a closed bag that stock readers open, holding what fjr recovers.

    rosbags' AnyReader (with ``metadata.yaml``) and the mcap library's indexed reader
    (summary, chunk and message indexes) must each give, per topic, as many messages as
    fjr's own recovery reads from the damaged bag; ``read_run`` of the copy is not flagged
    recovered and equals the recovered run.
    """
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagRecoveredWarning)
        damaged_run = read_run(damaged)
    assert damaged_run.recovered
    with pytest.raises(Exception):  # noqa: B017, PT011 - rosbags refuses it, in its own way
        AnyReader([damaged], default_typestore=TYPESTORE).open()
    assert cli.main(['bag', 'recover', str(damaged), '--out', str(out)]) == 0
    assert (out / 'metadata.yaml').is_file()
    with AnyReader([out], default_typestore=TYPESTORE) as reader:
        by_stock: dict[str, int] = {}
        for conn, _, _ in reader.messages():
            by_stock[conn.topic] = by_stock.get(conn.topic, 0) + 1
        assert reader.message_count == damaged_run.messages_read
    assert by_stock == damaged_run.counts
    mcap_file = out / f'{out.name}.mcap'
    with mcap_file.open('rb') as f:
        mreader = make_reader(f)
        summary = mreader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == damaged_run.messages_read
        by_mcap: dict[str, int] = {}
        for _, channel, _ in mreader.iter_messages():  # through the chunk indexes
            by_mcap[channel.topic] = by_mcap.get(channel.topic, 0) + 1
    assert by_mcap == damaged_run.counts
    with warnings.catch_warnings():
        warnings.simplefilter('error', BagRecoveredWarning)
        copy = read_run(out)
    assert not copy.recovered and copy.counts == damaged_run.counts
    for name in RUN_ARRAYS:
        assert np.array_equal(getattr(copy, name), getattr(damaged_run, name)), name
    return copy


def test_bag_recover_rewrites_a_truncated_bag_as_a_closed_one(
    long_bag: SimBag, tmp_path: Path
) -> None:
    """Cut inside the second chunk, at a chunk's end, and in the summary (metadata lost)."""
    with long_bag.mcap.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ci = summary.chunk_indexes
    size = long_bag.mcap.stat().st_size
    for off in (
        ci[1].chunk_start_offset + ci[1].chunk_length // 2,
        ci[1].chunk_start_offset + ci[1].chunk_length,
        size - 100,
    ):
        bag = cut_copy(long_bag.mcap, off, tmp_path / f'cut{off}')
        copy = assert_recovered_copy_is_closed(bag, tmp_path / f'closed{off}')
        assert 0 < copy.t.size <= long_bag.ref.t.size
        assert_prefix_of(copy, long_bag.ref)
    assert copy.t.size == long_bag.ref.t.size  # cut in the summary: nothing lost


def test_bag_recover_refuses_what_it_cannot_recover(
    short_bag: SimBag, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = cut_copy(short_bag.mcap, 8, tmp_path / 'empty')  # the magic only
    assert cli.main(['bag', 'recover', str(bag)]) == 2
    assert 'no complete message' in capsys.readouterr().err
    assert cli.main(['bag', 'recover', str(tmp_path / 'missing')]) == 2
    assert 'no *.mcap file' in capsys.readouterr().err
    whole = cut_copy(short_bag.mcap, short_bag.mcap.stat().st_size, tmp_path / 'whole')
    assert cli.main(['bag', 'recover', str(whole)]) == 0  # default out: whole-recovered
    assert (tmp_path / 'whole-recovered' / 'metadata.yaml').is_file()
    assert cli.main(['bag', 'recover', str(whole)]) == 2  # it exists now: not overwritten
    assert 'exists already' in capsys.readouterr().err


@dataclass
class SimBag:
    bag: Path
    mcap: Path
    ref: Run
    extents: list[Extent]


def sim_bag(root: Path, duration: float) -> SimBag:
    res = simulate(load_scenario('sim1'), root, duration=duration)
    mcap_file = res.bag / f'{res.bag.name}.mcap'
    return SimBag(res.bag, mcap_file, read_run(res.bag), message_extents(mcap_file))


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory: pytest.TempPathFactory) -> SimBag:
    """Sim 1 for 0.2 s: 870 messages, all in one chunk (plus the summary)."""
    return sim_bag(tmp_path_factory.mktemp('sim1_short'), 0.2)


@pytest.fixture(scope='module')
def long_bag(tmp_path_factory: pytest.TempPathFactory) -> SimBag:
    """Sim 1 for 3 s: about 2.6 MB, three chunks."""
    return sim_bag(tmp_path_factory.mktemp('sim1_long'), 3.0)


def test_intact_bag_reads_normally(short_bag: SimBag) -> None:
    assert not short_bag.ref.recovered
    steps = 201  # t_0 ... t_200
    per_step = 1 + len(JOINTS)  # the sample, the commands
    states = len(JOINTS) * len(range(0, steps, CS_EVERY))
    windows = 2  # windows 0 and 1 (0 ... 1 s) cover the run
    tf = len(range(0, steps, 20))  # /tf every 20 ms of samples
    assert short_bag.ref.counts == {
        JOINT_STATES: steps,
        **dict.fromkeys(CMD_TOPICS, steps),
        **dict.fromkeys(CS_TOPICS, states // len(JOINTS)),
        REFERENCE: windows,
        RUN_INFO: 1,
        '/robot_description': 1,
        '/tf': tf,
    }
    assert (
        short_bag.ref.messages_read
        == len(short_bag.extents)
        == (2 + per_step * steps + states + windows + tf)
    )
    with warnings.catch_warnings():
        warnings.simplefilter('error', BagRecoveredWarning)
        assert not read_run(short_bag.bag).recovered


def test_bag_without_metadata_recovers_everything(short_bag: SimBag, tmp_path: Path) -> None:
    size = short_bag.mcap.stat().st_size
    bag = cut_copy(short_bag.mcap, size, tmp_path / 'whole')
    run = read_recovered(bag)
    assert run.recovery['complete'] and run.messages_read == len(short_bag.extents)
    assert run.counts == short_bag.ref.counts
    assert_prefix_of(run, short_bag.ref)
    assert np.array_equal(run.t, short_bag.ref.t)
    assert np.array_equal(run.voltage, short_bag.ref.voltage)
    assert run.diagnostics == short_bag.ref.diagnostics
    for key, arr in short_bag.ref.controller_state.items():
        assert np.array_equal(run.controller_state[key], arr), key


def test_truncated_single_chunk_at_chosen_offsets(short_bag: SimBag, tmp_path: Path) -> None:
    """Inside the header, the schemas, at message boundaries (±1 byte), in the summary."""
    ext = short_bag.extents
    size = short_bag.mcap.stat().st_size
    offsets = {
        0,
        5,
        8,
        20,
        60,
        ext[0].end - 1,
        ext[0].end,
        ext[1].end,
        ext[12].end - 1,
        ext[12].end,
        ext[12].end + 1,
        ext[len(ext) // 2].end,
        ext[-1].end - 1,
        ext[-1].end,
        ext[-1].end + 10,
        size - 1,
    }
    for off in sorted(offsets):
        check_cut(short_bag.mcap, ext, short_bag.ref, off, tmp_path / f'cut{off}')


def test_truncated_multi_chunk_at_chunk_boundaries(long_bag: SimBag, tmp_path: Path) -> None:
    """Exactly at, just before and just after each chunk record; inside message indexes."""
    with long_bag.mcap.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 3
    offsets: set[int] = set()
    for ci in summary.chunk_indexes:
        start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
        offsets |= {start, start + 50, end - 1, end, end + ci.message_index_length // 2}
    for off in sorted(offsets):
        check_cut(long_bag.mcap, long_bag.extents, long_bag.ref, off, tmp_path / f'cut{off}')


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(0.0, 1.0))
def test_truncated_anywhere_gives_the_complete_prefix(
    short_bag: SimBag, tmp_path: Path, fraction: float
) -> None:
    size = short_bag.mcap.stat().st_size
    check_cut(
        short_bag.mcap, short_bag.extents, short_bag.ref, round(fraction * size), tmp_path / 'cut'
    )


def test_metadata_present_but_mcap_truncated_falls_back(long_bag: SimBag, tmp_path: Path) -> None:
    off = long_bag.extents[len(long_bag.extents) // 2].end
    bag = cut_copy(long_bag.mcap, off, tmp_path / 'bag')
    shutil.copy(long_bag.bag / 'metadata.yaml', bag / 'metadata.yaml')
    run = read_recovered(bag)
    assert 'metadata.yaml present' in run.recovery['reason']
    assert run.messages_read == len(long_bag.extents) // 2 + 1
    assert_prefix_of(run, long_bag.ref)


def test_mcap_file_path_and_find_bags(short_bag: SimBag, long_bag: SimBag, tmp_path: Path) -> None:
    root = tmp_path / 'runs'
    shutil.copytree(short_bag.bag, root / 'closed')
    killed = cut_copy(long_bag.mcap, long_bag.extents[-1].end, root / 'killed')
    assert find_bags([root]) == [root / 'closed', killed]
    assert find_bags([killed]) == [killed]
    run = read_recovered(killed / 'killed.mcap')
    assert run.messages_read == len(long_bag.extents)
    assert cli.main(['report', str(root)]) == 0


def test_not_recoverable(tmp_path: Path) -> None:
    bag = tmp_path / 'junk'
    bag.mkdir()
    (bag / 'junk.mcap').write_bytes(b'PK\x03\x04 not an mcap file')
    with pytest.raises(BagError, match='not an MCAP file'):
        read_run(bag)
    (bag / 'junk.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='nothing was ever flushed'):
        read_run(bag)
    assert cli.main(['report', str(bag)]) == 2
    with pytest.raises(BagError, match='neither metadata.yaml nor'):
        read_run(tmp_path)


def test_writer_keeps_everything_in_memory_until_a_chunk_is_full(tmp_path: Path) -> None:
    """The loss bound's premise, checked on the writer itself: the file stays empty until more
    than 1 MiB of records has been written, then holds whole chunks only."""
    bag = tmp_path / 'bag'
    cdr = serialize_message(
        make_joint_state(RCLPY_CLASSES, 0, state_names(JOINTS), [1.0] * 6, [2.0] * 6, [3.0] * 6)
    )
    record = RECORD_OVERHEAD + len(cdr)
    mcap_file = bag / 'bag.mcap'
    with BagWriter(bag, JOINTS) as writer:
        k = 0
        while mcap_file.stat().st_size == 0:
            writer.write_raw(JOINT_STATES, k * STEP_NS, cdr)
            k += 1
        assert (k - 1) * record <= CHUNK_BYTES < (k + 1) * record + 20_000  # + definitions
        rec = recover_mcap(mcap_file)
        assert rec.chunks == 1 and len(rec.messages) == k and not rec.partial_chunk_messages
        size = mcap_file.stat().st_size
        for j in range(k, k + CHUNK_BYTES // record - 1):
            writer.write_raw(JOINT_STATES, j * STEP_NS, cdr)
        assert mcap_file.stat().st_size == size  # no flush per message
    assert (bag / 'metadata.yaml').is_file()


# -- SIGKILL of a real recorder ---------------------------------------------------------------


@pytest.fixture(scope='module')
def graph(stream_graph: StreamGraph) -> StreamGraph:
    """The session's stream publishers (conftest)."""
    return stream_graph


#: Size of the file system of the full-disk test: room for the first chunk, not the second.
SMALL_DISK = '2m'


@pytest.fixture
def bag_dir(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Path]:
    """Where the recorder writes its bag: ``tmp_path``, or (``param`` ``'small-disk'``) a
    :data:`SMALL_DISK` tmpfs mounted for the test (skipped where mounting is not allowed)."""
    if getattr(request, 'param', None) != 'small-disk':
        yield tmp_path / 'bag'
        return
    disk = tmp_path / 'disk'
    disk.mkdir()
    mounted = subprocess.run(
        ['mount', '-t', 'tmpfs', '-o', f'size={SMALL_DISK}', 'tmpfs', str(disk)],
        capture_output=True,
        text=True,
    )
    if mounted.returncode:
        pytest.skip(
            f'cannot mount a {SMALL_DISK} tmpfs (needs root or CAP_SYS_ADMIN): '
            f'{mounted.stderr.strip()}'
        )
    try:
        yield disk / 'bag'
    finally:
        subprocess.run(['umount', str(disk)], check=True)


@pytest.fixture
def recorder(graph: StreamGraph, tmp_path: Path, bag_dir: Path) -> Iterator[RecorderProcess]:
    """``python -m fjr_record.recorder`` with a run_info file, matched with ``graph``."""
    wait_for(
        lambda: all(graph.node.count_subscribers(t) == 0 for t in STREAM_TOPICS),
        START_TIMEOUT,
        'an empty graph (no recorder of a previous test)',
    )
    graph.renew_latched()  # no reference window of an earlier test for this recorder
    info_file = tmp_path / 'run_info.json'
    info_file.write_text(json.dumps(RUN_INFO_DOC))
    bag, log = bag_dir, tmp_path / 'recorder.log'
    args = [
        sys.executable,
        '-m',
        'fjr_record.recorder',
        '--ros-args',
        '-p',
        f'bag_path:={bag}',
        '-p',
        f'joint_names:=[{",".join(JOINTS)}]',
        '-p',
        f'run_info_file:={info_file}',
        '-p',
        'min_publishers:=1',
        *STREAM_PUBLISHER_EXPECTED,
    ]
    with log.open('wb') as out:
        proc = subprocess.Popen(args, env=graph.env, stdout=out, stderr=subprocess.STDOUT)
    rec = RecorderProcess(proc, log, bag)
    try:
        wait_for(
            lambda: all(
                graph.node.count_subscribers(t) >= 1
                and graph.pubs[t].get_subscription_count() >= 1
                for t in STREAM_TOPICS
            ),
            START_TIMEOUT,
            'the subscriptions',
            rec,
        )
        wait_for(
            lambda: 'ready: every stream topic' in rec.output(),
            START_TIMEOUT,
            "the recorder's readiness log",
            rec,
        )
        yield rec
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)


RUN_INFO_DOC = {'joint_names': JOINTS, 'scenario': 'recovery-test', 'km_nm_per_a': KM}


def reference_point(k: int) -> tuple[list[float], list[float]]:
    """θd and θ̇d of every joint at grid point k."""
    return [k / 4 + i for i in range(len(JOINTS))], [-k / 8 - i for i in range(len(JOINTS))]


def reference_window(j: int) -> bytes:
    """Window j (points j W ... (j + 1) W, t_0 = 0), encoded as the trajectory node does."""
    ks = range(j * WINDOW, (j + 1) * WINDOW + 1)
    return encode_window(
        grid_window(
            0,
            JOINTS,
            j * WINDOW,
            STEP_NS,
            np.array([reference_point(k)[0] for k in ks]),
            np.array([reference_point(k)[1] for k in ks]),
        )
    )


def step_messages(k: int) -> list[tuple[str, Any, int]]:
    """``(topic, message, header stamp)`` of control step k as the graph publishes them.

    Samples and commands every step, stamped k ms; controller states every CS_EVERY-th
    step; reference windows 0 and 1 at the start and window j + 1 when the run enters
    window j, stamped t_0 = 0 (raw CDR, as the trajectory node publishes them). JointState
    values encode (k, topic index).
    """
    ns = k * STEP_NS
    out: list[tuple[str, Any, int]] = []
    windows = [0, 1] if k == 0 else [k // WINDOW + 1] if k % WINDOW == 0 else []
    out += [(REFERENCE, reference_window(j), 0) for j in windows]
    for i, topic in enumerate(STREAM_TOPICS):
        if topic == REFERENCE or (topic in CS_TOPICS and k % CS_EVERY):
            continue
        joint = topic.split('/')[1]
        names = (
            [joint]
            if topic in CMD_TOPICS
            else controller_state_names(joint)
            if topic in CS_TOPICS
            else state_names(JOINTS)
        )
        n = len(names)
        out.append(
            (
                topic,
                make_joint_state(
                    RCLPY_CLASSES, ns, names, [k + 0.5] * n, [float(i)] * n, [-k - 0.25] * n
                ),
                ns,
            )
        )
    return out


@dataclass
class Published:
    """What the test process published: per topic, in publishing order, the record size
    and the header stamp of each message."""

    sizes: dict[str, list[int]]
    stamps: dict[str, list[int]]

    def steps(self) -> int:
        return len(self.sizes[JOINT_STATES])


def publish(
    graph: StreamGraph,
    steps: int,
    on_step: Callable[[int], bool] | None = None,
    rate_hz: float = 1000.0,
) -> Published:
    """Publish up to ``steps`` steps at ``rate_hz``; ``on_step(k)`` False stops after step k.

    The pacing sleep sets the rate; it synchronises nothing.
    """
    sizes: dict[str, list[int]] = {t: [] for t in STREAM_TOPICS}
    stamps: dict[str, list[int]] = {t: [] for t in STREAM_TOPICS}
    t0 = time.perf_counter()
    for k in range(steps):
        for topic, msg, stamp in step_messages(k):
            graph.pubs[topic].publish(msg)
            data = msg if isinstance(msg, bytes) else serialize_message(msg)
            sizes[topic].append(RECORD_OVERHEAD + len(data))
            stamps[topic].append(stamp)
        if on_step is not None and not on_step(k):
            break
        lag = t0 + (k + 1) / rate_hz - time.perf_counter()
        if lag > 0:
            time.sleep(lag)
    return Published(sizes, stamps)


@dataclass
class OnDisk:
    """What the (possibly still growing) bag file holds, against what was published."""

    stamps: dict[str, list[int]]
    lost: dict[str, int]
    lost_messages: int
    lost_bytes: int


def on_disk(rec: RecorderProcess, published: Published) -> OnDisk:
    """Recover the bag file as it is now; every stream topic must hold a prefix."""
    stamps: dict[str, list[int]] = {t: [] for t in STREAM_TOPICS}
    sizes_on_disk: dict[str, list[int]] = {t: [] for t in STREAM_TOPICS}
    if rec.mcap.exists():
        r = recover_mcap(rec.mcap)
        for m in r.messages:
            topic = r.channels[m.channel_id].topic
            if topic in stamps:
                stamps[topic].append(stamp_ns_of_cdr(m.data))
                sizes_on_disk[topic].append(RECORD_OVERHEAD + len(m.data))
    lost: dict[str, int] = {}
    lost_bytes = 0
    for topic, got in stamps.items():
        sizes = published.sizes[topic]
        assert len(got) <= len(sizes)
        assert got == published.stamps[topic][: len(got)], f'{topic}: not a prefix'
        assert sizes_on_disk[topic] == sizes[: len(got)], f'{topic}: CDR sizes differ'
        lost[topic] = len(sizes) - len(got)
        lost_bytes += sum(sizes[len(got) :])
    return OnDisk(stamps, lost, sum(lost.values()), lost_bytes)


def max_messages_in(published: Published, budget: int) -> int:
    """Most published messages whose records fit into ``budget`` bytes (smallest first):
    a bound on the messages of one chunk, whatever order they were written in."""
    n = total = 0
    for size in sorted(s for sizes in published.sizes.values() for s in sizes):
        total += size
        if total > budget:
            break
        n += 1
    return n


def stream_reader_messages(mcap_file: Path) -> int:
    """Messages the ``mcap`` library's StreamReader yields before the truncation stops it."""
    n = 0
    with mcap_file.open('rb') as f:
        try:
            for rec in StreamReader(f).records:
                n += isinstance(rec, Message)
        except (McapError, struct.error, ValueError):
            pass
    return n


def check_killed_bag(rec: RecorderProcess, published: Published) -> tuple[Run, OnDisk]:
    """The common checks after a SIGKILL: a recovered contiguous prefix; report works."""
    assert not (rec.bag / 'metadata.yaml').exists()
    disk = on_disk(rec, published)
    run = read_recovered(rec.bag)
    files = run.recovery['files']
    assert len(files) == 1 and not files[0]['complete']
    assert run.messages_read == (
        stream_reader_messages(rec.mcap) + files[0]['partial_chunk_messages']
    )
    assert run.messages_read == 1 + sum(len(s) for s in disk.stamps.values())  # + run_info
    assert run.info == RUN_INFO_DOC
    n = len(disk.stamps[JOINT_STATES])
    assert n > 0
    assert np.array_equal(run.t, np.arange(n) * STEP_NS / 1e9)
    assert run.theta.tolist() == run.theta_m.tolist() == [[k + 0.5] * 3 for k in range(n)]
    assert run.current.tolist() == [[-k - 0.25] * 3 for k in range(n)]
    assert np.array_equal(run.motor_torque, np.array(KM) * run.current)
    # Voltages: zero-order hold of each joint's recorded commands (a prefix per joint) on
    # the samples up to the newest command.
    n_cmd = [len(disk.stamps[t]) for t in CMD_TOPICS]
    rows = min(n, max(n_cmd))
    assert np.array_equal(run.t_cmd, run.t[:rows])
    assert run.voltage.tolist() == [
        [-min(k, c - 1) - 0.25 if c else 0.0 for c in n_cmd] for k in range(rows)
    ]
    # The reference: the windows on disk (a prefix, 0 ... w - 1) cover the points up to w W.
    w = len(disk.stamps[REFERENCE])
    covered = min(n, w * WINDOW + 1) if w else 0
    assert np.array_equal(run.t_ref, run.t[:covered])
    assert run.theta_d.tolist() == [reference_point(k)[0] for k in range(covered)]
    assert run.theta_d_dot.tolist() == [reference_point(k)[1] for k in range(covered)]
    # Controller states: the stamps every joint's prefix holds.
    n_cs = min(len(disk.stamps[t]) for t in CS_TOPICS)
    if n_cs:
        cs_ks = [CS_EVERY * i for i in range(n_cs)]
        assert np.array_equal(run.controller_state['t'], np.array(cs_ks) * STEP_NS / 1e9)
        for field, _ in CONTROLLER_STATE_FIELDS:
            assert run.controller_state[field].tolist() == [[k + 0.5] * 3 for k in cs_ks]
    assert cli.main(['report', str(rec.bag)]) == 0
    return run, disk


def test_sigkill_loses_at_most_the_unwritten_chunk(
    graph: StreamGraph, recorder: RecorderProcess
) -> None:
    """3000 steps (about 2.5 MiB of records), every message delivered, then SIGKILL.

    Bound: the messages lost are those of the chunk the writer was filling, at most
    ``CHUNK_BYTES`` of records (here at most ``max_messages_in(..., CHUNK_BYTES)`` messages,
    about 1.2 s of steps).
    """
    published = publish(graph, 3000)
    assert sum(sum(s) for s in published.sizes.values()) > 2 * CHUNK_BYTES
    for topic, pub in graph.pubs.items():  # the recorder's DDS readers hold everything
        assert pub.wait_for_all_acked(Duration(seconds=FLUSH_TIMEOUT)), topic
    # The recorder needs a moment to write what DDS delivered; once it has, at most one
    # chunk's worth is missing from the file (if the writer kept more, this times out).
    wait_for(
        lambda: on_disk(recorder, published).lost_bytes <= CHUNK_BYTES,
        FLUSH_TIMEOUT,
        f'the bag file to hold all but <= {CHUNK_BYTES} bytes of records',
        recorder,
    )
    before = on_disk(recorder, published)
    recorder.proc.send_signal(signal.SIGKILL)
    assert recorder.proc.wait(timeout=10) == -signal.SIGKILL
    run, disk = check_killed_bag(recorder, published)
    assert disk.stamps == before.stamps  # the kill took nothing that was on disk
    bound = max_messages_in(published, CHUNK_BYTES)
    assert 0 < disk.lost_messages <= bound, (disk.lost_messages, bound)
    assert disk.lost_bytes <= CHUNK_BYTES
    # Whatever order the recorder wrote them in, the lost records fit into one chunk: the
    # steps lost on every per-step topic, and the samples lost, are bounded by it.
    step_bytes = sum(published.sizes[t][0] for t in PER_STEP_TOPICS)
    assert min(disk.lost[t] for t in PER_STEP_TOPICS) <= CHUNK_BYTES // step_bytes
    lost_samples = published.steps() - len(disk.stamps[JOINT_STATES])
    assert lost_samples == disk.lost[JOINT_STATES]
    assert lost_samples <= CHUNK_BYTES // published.sizes[JOINT_STATES][0]
    assert len(run.t) == published.steps() - lost_samples


def test_sigkill_mid_stream_recovers_a_contiguous_prefix(
    graph: StreamGraph, recorder: RecorderProcess
) -> None:
    """SIGKILL while messages flow at 1 kHz: a contiguous prefix of whole chunks survives."""
    kill_at = 2500  # about 2.1 MiB of records published by then: >= 2 chunks written
    killed: list[int] = []

    def on_step(k: int) -> bool:
        # from step 2500 on, once the recorder has a chunk on disk (a loaded machine may
        # keep it behind the publisher for seconds)
        if not killed and k >= kill_at and recorder.mcap.exists() and recorder.mcap.stat().st_size:
            recorder.proc.send_signal(signal.SIGKILL)
            killed.append(k)
        return not killed or k < killed[0] + 200  # keep publishing past the kill

    published = publish(graph, 120_000, on_step)
    assert killed, 'the recorder wrote no chunk in 120 000 steps'
    assert recorder.proc.wait(timeout=10) == -signal.SIGKILL
    run, disk = check_killed_bag(recorder, published)
    assert run.recovery['files'][0]['chunks'] >= 1
    assert disk.lost_messages >= 200 * len(PER_STEP_TOPICS)  # published after the kill
    # fjr bag recover: a closed bag with what the recovery reads, for stock tools too.
    assert recorder.bag is not None
    closed = assert_recovered_copy_is_closed(recorder.bag, recorder.bag.with_name('closed'))
    assert closed.t.size == run.t.size


def test_sigkill_before_the_first_chunk_loses_everything(
    graph: StreamGraph, recorder: RecorderProcess
) -> None:
    """Fewer than 1 MiB of records: the writer has written nothing, not even the MCAP header."""
    published = publish(graph, 100)
    for topic, pub in graph.pubs.items():
        assert pub.wait_for_all_acked(Duration(seconds=FLUSH_TIMEOUT)), topic
    assert sum(sum(s) for s in published.sizes.values()) < CHUNK_BYTES // 2
    recorder.proc.send_signal(signal.SIGKILL)
    assert recorder.proc.wait(timeout=10) == -signal.SIGKILL
    assert recorder.mcap.stat().st_size == 0
    with pytest.raises(BagError, match='nothing was ever flushed'):
        read_run(recorder.bag)
    assert cli.main(['report', str(recorder.bag)]) == 2


@pytest.mark.parametrize('bag_dir', ['small-disk'], indirect=True)
def test_full_disk_stops_the_recorder_with_a_recoverable_bag(
    graph: StreamGraph, recorder: RecorderProcess, tmp_path: Path
) -> None:
    """The disk fills while the recorder writes its second chunk: it says so, naming the bag
    and the error, exits 9, and leaves a bag that reads up to its last complete chunk."""

    # until the recorder stops (however far behind the publisher a loaded machine keeps it)
    published = publish(graph, 120_000, lambda k: recorder.proc.poll() is None)
    assert recorder.proc.wait(timeout=FLUSH_TIMEOUT) == ExitCode.RECORD_FAILED, recorder.output()
    assert published.steps() < 120_000, 'the recorder never stopped: the disk did not fill'
    text = recorder.output()
    assert f'cannot write the bag {recorder.bag}' in text, text
    assert 'No space left on device (ENOSPC)' in text, text
    assert f'fjr bag recover {recorder.bag}' in text, text
    assert 'Traceback' not in text, text
    run, disk = check_killed_bag(recorder, published)
    assert run.recovery['files'][0]['chunks'] >= 1
    closed = assert_recovered_copy_is_closed(recorder.bag, tmp_path / 'closed')
    assert closed.t.size == run.t.size > 0
