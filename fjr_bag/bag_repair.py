"""``fjr bag recover``: an unfinalised bag rewritten as a closed one that stock tools open.

A recorder that was SIGKILLed, or whose disk filled up, leaves an MCAP file without summary,
footer or ``metadata.yaml`` (:mod:`fjr_bag.bag_recover` reads it for fjr's own tools).
:func:`recover_bag` writes what that file holds -- every message of its complete chunks and
the complete messages at the start of a truncated uncompressed last chunk, in file order,
with their log times -- into a new bag directory through
:class:`~fjr_bag.bag_write.BagWriter`, the recorder's own writer: MCAP summary, chunk
and message indexes, the ``rosbag2`` metadata record and ``metadata.yaml``. rosbags'
:class:`~rosbags.highlevel.AnyReader` and the ``mcap`` library's readers open the result.
The damaged bag is left as it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
from pathlib import Path

from fjr_bag.bag_recover import RecoveredMcap, recover_mcap
from fjr_bag.bag_write import TYPESTORE, BagWriter
from fjr_bag.errors import BagError
from fjr_msgs_py.contract import RUN_INFO, STRING_TYPE, command_topic

_COMMAND_SUFFIX = command_topic('x')[len('/x') :]  # '/voltage_command'


@dataclass
class RecoveryReport:
    """What :func:`recover_bag` salvaged.

    Attributes
    ----------
    source, out : Path
        The damaged bag directory and the closed bag written.
    messages : int
        Messages written to ``out``.
    per_topic : dict of str to int
        Messages written per topic.
    chunks, partial_chunk_messages : int
        Complete chunks read, and messages salvaged from a truncated last chunk.
    dropped : dict of str to int
        Messages not written, per topic (a topic outside fjr's contract for the bag's
        joints, or a message without channel record).
    notes : list of str
        Per file: why its scan stopped (``recover_mcap``'s note).
    """

    source: Path
    out: Path
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    chunks: int = 0
    partial_chunk_messages: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """One paragraph for the command line."""
        lost = (
            f'; not written: {", ".join(f"{t} {n}" for t, n in sorted(self.dropped.items()))}'
            if self.dropped
            else ''
        )
        return (
            f'{self.out}: {self.messages} messages from {self.chunks} complete chunk(s)'
            + (
                f' + {self.partial_chunk_messages} from a truncated one'
                if self.partial_chunk_messages
                else ''
            )
            + f' of {self.source} ({"; ".join(self.notes)}){lost}'
        )


def _joint_names(recs: list[RecoveredMcap]) -> list[str]:
    """The run's joints: from ``/fjr/run_info``, else from the command topics' names."""
    for rec in recs:
        ids = {cid for cid, ch in rec.channels.items() if ch.topic == RUN_INFO}
        for m in rec.messages:
            if m.channel_id in ids:
                try:
                    text = TYPESTORE.deserialize_cdr(m.data, STRING_TYPE).data
                    return [str(j) for j in json.loads(text)['joint_names']]
                except Exception:  # noqa: BLE001 - not a run description: use the channels
                    break
    names = [
        ch.topic[1 : -len(_COMMAND_SUFFIX)]
        for rec in recs
        for ch in rec.channels.values()
        if ch.topic.endswith(_COMMAND_SUFFIX) and ch.topic.count('/') == 2
    ]
    return list(dict.fromkeys(names))


def default_out(source: Path) -> Path:
    """``<bag>-recovered`` next to the damaged bag."""
    source = Path(source)
    return source.with_name(f'{source.name}-recovered')


def recover_bag(source: Path, out: Path | None = None) -> RecoveryReport:
    """Rewrite the bag directory (or ``.mcap`` file) ``source`` as a closed bag ``out``.

    Parameters
    ----------
    source : Path
        A bag directory with one or more ``*.mcap`` files (with or without
        ``metadata.yaml``), or an ``.mcap`` file.
    out : Path, optional
        The bag directory to create (must not exist); default :func:`default_out`.

    Returns
    -------
    RecoveryReport

    Raises
    ------
    BagError
        If ``source`` holds no MCAP file, recovery finds no message, the joints cannot be
        told, or ``out`` exists.
    """
    source = Path(source)
    mcaps = (
        [source] if source.is_file() else sorted(source.glob('*.mcap')) if source.is_dir() else []
    )
    if not mcaps:
        raise BagError(f'{source}: no *.mcap file to recover')
    recs = [recover_mcap(m) for m in mcaps]
    if not any(r.messages for r in recs):
        raise BagError(
            f'{source}: no complete message to recover ('
            + '; '.join(f'{r.path.name}: {r.note}' for r in recs)
            + ')'
        )
    names = _joint_names(recs)
    if not names:
        raise BagError(
            f'{source}: neither {RUN_INFO} nor a /<joint>{_COMMAND_SUFFIX} '
            'channel: not an fjr bag, the joints are unknown'
        )
    out = default_out(source if source.is_dir() else source.parent) if out is None else out
    report = RecoveryReport(source=source, out=Path(out))
    with BagWriter(Path(out), names) as bag:
        known = set(bag.topics)
        for rec in recs:
            report.chunks += rec.chunks
            report.partial_chunk_messages += rec.partial_chunk_messages
            report.notes.append(f'{rec.path.name}: {rec.note}')
            if rec.orphans:
                report.dropped['(no channel record)'] = (
                    report.dropped.get('(no channel record)', 0) + rec.orphans
                )
            for m in rec.messages:
                topic = rec.channels[m.channel_id].topic
                if topic not in known:
                    report.dropped[topic] = report.dropped.get(topic, 0) + 1
                    continue
                bag.write_raw(topic, m.log_time, m.data)
        report.per_topic = {t: n for t, n in bag.counts.items() if n}
    report.messages = sum(report.per_topic.values())
    report.out = bag.path
    return report
