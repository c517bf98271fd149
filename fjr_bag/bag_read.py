"""Reading fjr bags into arrays: :func:`read_run` and the :class:`Run` it returns.

A finalised one-file MCAP bag is read by its chunk and message indexes
(:mod:`fjr_bag.bag_index`), any other finalised bag with rosbags'
:class:`~rosbags.highlevel.AnyReader`, one that was never finalised (its recorder was killed)
with :mod:`fjr_bag.bag_recover`; either way the messages of fjr's JointState topics are
decoded a topic at a time, vectorised (:mod:`fjr_bag.bag_decode`), into the same arrays as
message by message (``test/test_bag_read.py``). Messages whose layout is not the contract's
are skipped and counted (:class:`BagMalformedWarning`). docs/performance.md, "Reading a bag
back".
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import partial, reduce
import json
from pathlib import Path
from typing import Any, Callable, Iterator
import warnings

import numpy as np

from fjr_bag.bag_decode import (
    JointStateTopic,
    Pick,
    decode_windows,
    pick_command,
    pick_positions,
    pick_state,
    usable,
)
from fjr_bag.bag_index import Batch, reader_batches
from fjr_bag.errors import BagError
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    JOINT_STATES,
    REFERENCE,
    RUN_INFO,
    command_topic,
    controller_state_topic,
    motor_name,
)
from fjr_msgs_py.convert import NS_PER_S, stamp_to_ns
from fjr_msgs_py.reference import T0_NOT_STARTED_NS, ReferenceTrack


@dataclass
class Run:
    """Arrays of one recorded run, indexed by control step. Shapes: (N,) or (N, n).

    ``t`` holds the stamps [s] of the plant samples; command arrays hold one entry per
    recorded command (their own stamps in ``t_cmd``).

    ``recovered`` is True when the bag was not finalised (no ``metadata.yaml`` or no MCAP
    summary, e.g. the recorder was SIGKILLed) and was read by :func:`recover_mcap`;
    ``recovery`` then describes what was salvaged. ``messages_read`` counts the messages
    read from the bag, either way.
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
    recovered: bool = False
    messages_read: int = 0
    recovery: dict[str, Any] = field(default_factory=dict)


#: The run's state arrays, one row per plant sample (what :func:`controlled_span` trims).
STATE_FIELDS = (
    't',
    'theta',
    'theta_dot',
    'joint_torque',
    'theta_m',
    'theta_m_dot',
    'motor_torque',
    'current',
)


def controlled_span(run: Run) -> tuple[Run, int, int]:
    """The run from its first command's stamp to one period after its last one.

    The metrics judge the controllers while they were in charge. A hardware driver that
    outlives the controller manager (``fjr run --composed --hardware fjr/TopicBridge`` in
    real time: the plant node as driver has no end of its own) publishes samples before the
    manager's first read and after its last command, until it is stopped, its motors at 0 V
    by its command timeout (the arm sags under gravity); the recorder keeps them: the bag
    holds what happened, the metrics leave it out. A run whose first and last samples are
    answered (every lockstep and offline run) is returned as it is.

    Returns
    -------
    run : Run
        ``run``, or a copy whose state arrays hold only the controlled span.
    before, after : int
        The samples left out before it and after it (both 0: ``run`` itself).
    """
    if not run.t.size or not run.t_cmd.size:
        return run, 0, 0
    eps = float(run.info.get('control_period_s') or 0.001)
    first, last = float(np.min(run.t_cmd)), float(np.max(run.t_cmd))
    early = run.t < first - 1e-6 * eps
    late = run.t > last + eps * (1.0 + 1e-6)
    before, after = int(np.count_nonzero(early)), int(np.count_nonzero(late))
    if not (before or after):
        return run, 0, 0
    keep = ~(early | late)
    return replace(run, **{f: getattr(run, f)[keep] for f in STATE_FIELDS}), before, after


def read_run(path: Path) -> Run:
    """Read a bag written by the simulator or the recorder into a :class:`Run`.

    Messages are keyed by their header stamp; a message repeated with the same stamp (a
    retransmission) is kept once.

    A bag that was never finalised -- a directory with a ``*.mcap`` file but no
    ``metadata.yaml``, or whose MCAP file has no summary (the recorder was SIGKILLed) -- is
    recovered with :func:`recover_mcap`: every complete message of the file is read up to the
    truncation. The run is then flagged (``run.recovered``, ``run.recovery``) and a
    :class:`BagRecoveredWarning` is issued. ``path`` may also be such a ``.mcap`` file.

    Raises
    ------
    BagError
        If the bag cannot be opened or recovered, or lacks ``/fjr/run_info`` or
        ``/joint_states``.
    """
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap':
        return _read_recovered(path, [path], f'{path.name} read without its bag directory')
    mcaps = sorted(path.glob('*.mcap')) if path.is_dir() else []
    if not (path / 'metadata.yaml').is_file():
        if mcaps:
            return _read_recovered(path, mcaps, 'no metadata.yaml: the bag was not closed')
        raise BagError(f'{path}: not a rosbag2 bag: neither metadata.yaml nor a *.mcap file')
    run = _read_indexed(path)
    if run is not None:
        return run
    try:
        from rosbags.highlevel import AnyReader  # here: importing Run costs no rosbags

        from fjr_bag.bag_write import TYPESTORE

        reader = AnyReader([path], default_typestore=TYPESTORE)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types
        if mcaps:
            return _read_recovered(
                path, mcaps, f'metadata.yaml present but rosbags cannot open the bag ({exc})'
            )
        raise BagError(f'{path}: not a readable rosbag2 bag: {exc}') from exc
    try:
        run = _read(reader, _reader_source(reader), path)
    finally:
        reader.close()
    run.messages_read = sum(run.counts.values())
    return run


class BagMalformedWarning(UserWarning):
    """:func:`read_run` skipped messages whose layout is not the contract's (counted)."""


class BagRecoveredWarning(UserWarning):
    """:func:`read_run` read an unfinalised bag; messages after the truncation are lost."""


def _read_recovered(path: Path, mcaps: list[Path], reason: str) -> Run:
    from fjr_bag.bag_recover import RecoveredReader, recover_mcap

    recs = [recover_mcap(m) for m in mcaps]
    n = sum(len(r.messages) for r in recs)
    summary = '; '.join(
        f'{r.path.name}: {len(r.messages)} messages from {r.chunks} complete chunk(s)'
        + (
            f' + {r.partial_chunk_messages} from a truncated chunk'
            if r.partial_chunk_messages
            else ''
        )
        + (f', {r.orphans} without channel' if r.orphans else '')
        + f', {r.valid_bytes} of {r.size} bytes usable ({r.note})'
        for r in recs
    )
    if n == 0:
        raise BagError(
            f'{path}: {reason}, and recovery found no complete message ({summary})'
            '; a SIGKILL before the first chunk is written loses everything'
        )
    try:
        rec_reader = RecoveredReader(recs)
        run = _read(rec_reader, _reader_source(rec_reader), path)
    except BagError as exc:
        raise BagError(f'{exc} ({reason}; recovered {n} messages: {summary})') from exc
    except Exception as exc:  # noqa: BLE001 - a message that does not deserialise
        raise BagError(f'{path}: recovered {n} messages but cannot decode them: {exc}') from exc
    run.recovered = True
    run.messages_read = n
    run.recovery = {
        'reason': reason,
        'messages': n,
        'complete': all(r.complete for r in recs),
        'files': [
            {
                'file': str(r.path),
                'size': r.size,
                'valid_bytes': r.valid_bytes,
                'complete': r.complete,
                'chunks': r.chunks,
                'partial_chunk_messages': r.partial_chunk_messages,
                'orphans': r.orphans,
                'note': r.note,
            }
            for r in recs
        ],
    }
    warnings.warn(
        f'{path}: recovered an unfinalised bag ({reason}): {summary}',
        BagRecoveredWarning,
        stacklevel=3,
    )
    return run


class _SummaryReader:
    """What :func:`_read` needs of a reader, for a finalised MCAP file read by its indexes.

    ``deserialize`` decodes the run description and the diagnostics with the ``mcap_ros2``
    decoder of the definition stored in the file (as rosbags' reader uses the stored
    definitions; this one needs no typestore import), anything else with rosbags' Jazzy
    typestore (:data:`~fjr_bag.bag_write.TYPESTORE`, imported then).
    """

    #: Types decoded by mcap_ros2 (those read for every bag).
    DECODED = ('std_msgs/msg/String', 'diagnostic_msgs/msg/DiagnosticArray')

    def __init__(self, summary: Any) -> None:
        from fjr_bag.bag_index import Connection

        self._schemas = {}
        self.connections = []
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            msgtype = schema.name if schema is not None else ''
            self.connections.append(Connection(cid, ch.topic, msgtype))
            if schema is not None and schema.encoding == 'ros2msg':
                self._schemas.setdefault(msgtype, schema)
        self._decoders: dict[str, Any] = {}

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        if msgtype in self.DECODED and msgtype in self._schemas:
            if msgtype not in self._decoders:
                from mcap_ros2.decoder import DecoderFactory

                self._decoders[msgtype] = DecoderFactory().decoder_for(
                    'cdr', self._schemas[msgtype]
                )
            return self._decoders[msgtype](raw)
        from fjr_bag.bag_write import TYPESTORE

        return TYPESTORE.deserialize_cdr(raw, msgtype)


def _read_indexed(path: Path) -> Run | None:
    """:func:`read_run` of a finalised one-file MCAP bag by its indexes; None if it is not one.

    None sends the bag to rosbags' reader (and its fallbacks), which reads it message by
    message.
    """
    import yaml

    from fjr_bag.bag_index import NotIndexed, indexed_batches, indexed_topics

    try:
        text = (path / 'metadata.yaml').read_text()
        loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)  # libyaml's: 20x faster
        meta = yaml.load(text, Loader=loader)['rosbag2_bagfile_information']  # noqa: S506
        files = list(meta['relative_file_paths'])
    except Exception:  # noqa: BLE001 - anything unexpected: rosbags decides
        return None
    if len(files) != 1 or meta.get('storage_identifier') != 'mcap':
        return None
    mcap = path / files[0]
    if mcap.suffix != '.mcap' or not mcap.is_file():
        return None
    try:
        summary, topics = indexed_topics(mcap)
        cids = {t: c for c, t in topics.items()}

        def source(wanted: set[str] | None) -> Iterator[Batch]:
            only = None if wanted is None else {cids[t] for t in wanted if t in cids}
            return indexed_batches(mcap, summary, topics, only)

        run = _read(_SummaryReader(summary), source, path)
    except NotIndexed:
        return None
    run.messages_read = sum(run.counts.values())
    return run


def _reader_source(reader: Any) -> Callable[[set[str] | None], Iterator[Batch]]:
    """Batches of a rosbags-like reader's messages (all, or those of some topics)."""

    def source(wanted: set[str] | None) -> Iterator[Batch]:
        if wanted is None:
            return reader_batches(reader)
        conns = [c for c in reader.connections if c.topic in wanted]
        return reader_batches(reader, conns) if conns else iter(())

    return source


def _messages(batch: Batch) -> list[tuple[int, int, str, bytes]]:
    """(log time, position, topic, CDR) of every message of ``batch`` (copied out of it)."""
    return [
        (int(batch.log_time[i]), int(batch.position[i]), batch.topic, batch.payload(i))
        for i in range(len(batch.starts))
    ]


def _in_order(items: list[tuple[int, int, str, bytes]]) -> list[tuple[str, bytes]]:
    """(topic, CDR) of ``items`` in reading order (by their keys)."""
    items.sort(key=lambda m: (m[0], m[1]))
    return [(topic, raw) for _, _, topic, raw in items]


def _read(reader: Any, source: Callable[[set[str] | None], Iterator[Batch]], path: Path) -> Run:
    """The :class:`Run` of a bag whose messages ``source`` gives (all, or those of some topics).

    ``reader`` has ``connections`` (topic, msgtype) and ``deserialize(raw, msgtype)``.
    """
    msgtypes = {c.topic: c.msgtype for c in reader.connections}
    info: dict[str, Any] = {}
    for _, raw in _in_order([m for b in source({RUN_INFO}) for m in _messages(b)]):
        info = json.loads(reader.deserialize(raw, msgtypes[RUN_INFO]).data)
    if not info:
        raise BagError(f'{path}: no {RUN_INFO} message; not an fjr run')
    names = list(info['joint_names'])
    n = len(names)
    cmd_topics = {command_topic(j): j for j in names}
    cs_topics = {controller_state_topic(j): j for j in names}
    wanted = [*names, *(motor_name(j) for j in names)]
    fields = len(CONTROLLER_STATE_FIELDS)
    kinds: dict[str, tuple[Pick, tuple[int, ...]]] = {
        JOINT_STATES: (pick_state(wanted), (3, 2 * n))
    }
    kinds.update({t: (pick_command, ()) for t in cmd_topics})
    kinds.update({t: (pick_positions, (fields,)) for t in cs_topics})
    decoders: dict[str, JointStateTopic] = {}
    counts: dict[str, int] = {}
    first: dict[str, tuple[int, int]] = {}
    small: list[tuple[int, int, str, bytes]] = []  # the topics decoded message by message
    for batch in source(None):
        topic, k = batch.topic, len(batch.starts)
        if not k:
            continue
        i = int(np.lexsort((batch.position, batch.log_time))[0])
        key = (int(batch.log_time[i]), int(batch.position[i]))
        counts[topic] = counts.get(topic, 0) + k
        first[topic] = min(first.get(topic, key), key)
        if topic in kinds:
            if topic not in decoders:
                pick, shape = kinds[topic]
                check = partial(usable, topic, wanted=wanted, cmd_topics=cmd_topics, fields=fields)
                decoders[topic] = JointStateTopic(
                    topic, check, pick, shape, msgtypes.get(topic, ''), reader
                )
            decoders[topic].add(batch)
        elif topic in (REFERENCE, '/diagnostics'):
            small += _messages(batch)
    counts = {t: counts[t] for t in sorted(counts, key=lambda t: first[t])}
    ordered = _in_order(small)
    windows = decode_windows([raw for topic, raw in ordered if topic == REFERENCE])
    diags: list[dict[str, Any]] = []
    for topic, raw in ordered:
        if topic == REFERENCE:
            continue
        msg = reader.deserialize(raw, msgtypes[topic])
        for st in msg.status:
            diags.append(
                {
                    't': stamp_to_ns(msg.header.stamp) / NS_PER_S,
                    'name': st.name,
                    'level': int(st.level),
                    'message': st.message,
                    'hardware_id': st.hardware_id,
                    'values': {kv.key: kv.value for kv in st.values},
                }
            )
    malformed = {t: d.malformed for t, d in decoders.items() if d.malformed}
    if malformed:
        warnings.warn(
            BagMalformedWarning(
                f"{path}: skipped messages that are not the contract's: "
                + ', '.join(f'{t} {k}' for t, k in sorted(malformed.items()))
            ),
            stacklevel=3,
        )

    def per_stamp(topic: str) -> tuple[np.ndarray, np.ndarray]:
        if topic in decoders:
            return decoders[topic].first_per_stamp()
        return np.zeros(0, dtype=np.int64), np.zeros((0, *kinds[topic][1]))

    st_arr, arr = per_stamp(JOINT_STATES)  # (N,), (N, 3, 2n)
    if not len(st_arr):
        raise BagError(
            f'{path}: no usable {JOINT_STATES} messages'
            + (
                f' ({malformed[JOINT_STATES]} skipped: an fjr bag has the joints, '
                'then <joint>_motor entries; bags recorded before that contract are '
                'not readable)'
                if malformed.get(JOINT_STATES)
                else ''
            )
        )
    t = st_arr / NS_PER_S
    th, thm = arr[:, 0, :n], arr[:, 0, n:]
    thd, thmd = arr[:, 1, :n], arr[:, 1, n:]
    tau, cur = arr[:, 2, :n], arr[:, 2, n:]
    km = np.asarray(info.get('km_nm_per_a', [np.nan] * n), dtype=float)
    # The reference the controllers used: the windows sampled at each sample's stamp.
    # (real time: the windows held at the first point before the first sample give way to
    # the trajectory's t_0, whatever order they were recorded in)
    windows = [w for w in windows if w.t0_ns != T0_NOT_STARTED_NS] or windows
    track = ReferenceTrack(names, keep=max(1, len(windows)))
    track.add_many(windows)
    covered, thr, thrd = track.sample_many(st_arr)
    t_ref = st_arr[covered].astype(float) / NS_PER_S
    # Voltages in force at each sample: each joint's newest command stamped at or before it
    # (zero-order hold; 0 V before a joint's first command).
    volt = np.zeros((len(st_arr), n))
    last_cmd = -1
    for i, j in enumerate(names):
        cs_st, vals = per_stamp(command_topic(j))
        if len(cs_st):
            pos = np.searchsorted(cs_st, st_arr, side='right') - 1
            volt[:, i] = np.where(pos >= 0, vals[np.maximum(pos, 0)], 0.0)
            last_cmd = max(last_cmd, int(cs_st[-1]))
    keep = st_arr <= last_cmd
    cs: dict[str, np.ndarray] = {}
    states = [per_stamp(controller_state_topic(j)) for j in names]
    common = reduce(np.intersect1d, [s for s, _ in states]) if names else np.zeros(0, np.int64)
    if len(common):
        carr = np.stack([v[np.searchsorted(s, common)] for s, v in states], axis=1)  # (N, n, F)
        for i, (f, _) in enumerate(CONTROLLER_STATE_FIELDS):
            cs[f] = carr[:, :, i]
        cs['t'] = common.astype(float) / NS_PER_S
    return Run(
        path=path,
        info=info,
        joint_names=names,
        t=t,
        theta=th,
        theta_dot=thd,
        joint_torque=tau,
        theta_m=thm,
        theta_m_dot=thmd,
        motor_torque=km * cur,
        current=cur,
        t_ref=t_ref,
        theta_d=thr,
        theta_d_dot=thrd,
        t_cmd=t[keep],
        voltage=volt[keep],
        controller_state=cs,
        diagnostics=diags,
        counts=counts,
    )


def raw_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Topic -> [(log time [ns], CDR bytes)] of every message of a bag, in the file's order.

    For comparing bags byte for byte (e.g. the loop's topics of a manager run and of
    ``fjr simulate``); ``path`` is the bag directory.
    """
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with next(Path(path).glob('*.mcap')).open('rb') as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((m.log_time, bytes(m.data)))
    return out
