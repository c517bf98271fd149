"""What the recorder keeps as data while a foreign publisher is matched on a topic.

rclpy does not say which publisher sent a message. While only the expected publishers are
matched on a topic (:meth:`fjr_msgs_py.guard.PublisherGuard.clean`), every message is the
graph's own and is recorded as it is. Once a foreign one was matched too, the topic is
*dirty* for the rest of the recording (when the expected publisher has left, a lone foreign
one would look clean by the count), and a message is recorded as data only if it could be
the graph's own:

- its layout is the contract's for that topic (the exact names, finite values; a reference
  window carries every joint);
- its stamp is on the run's sample grid (t0 + k · period, when the period is known), newer
  than the topic's last recorded stamp, and not ahead of the run: a sample no later than the
  newest command (lockstep) or than the node clock plus
  :data:`~fjr_msgs_py.convert.MAX_FUTURE_NS` (real time); a command or controller state no
  later than the newest recorded sample.

Anything else is *suspect*: counted per topic, never recorded. A plausible message is held
back until the causally following stream (every joint's commands for a sample, samples for
a command) is :data:`HOLD_PERIODS` periods past it: a second message with its stamp
but other bytes is a *conflict* (one of the two is foreign), and then neither is recorded;
conflicts are counted and their stamps listed. So a spoof with the stamp of a real sample
never reaches the data, whichever arrives first, as long as the real one arrives within the
hold. A message with the same stamp and bytes as one held or written is a repetition
(lockstep retransmission) and is dropped silently.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

from fjr_msgs_py.cdr import JointStateReader
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    JOINT_STATES,
    REFERENCE,
    applied_names,
    command_topic,
    controller_state_topic,
    state_names,
)
from fjr_msgs_py.convert import MAX_FUTURE_NS
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.reference import T0_NOT_STARTED_NS, decode_window

#: Conflicting stamps listed per topic (the count goes on).
MAX_LISTED_CONFLICTS = 20
#: How far [ns] a stamp may lead the newest command (a sample) or sample (a command): under
#: a flood, one topic's queue may deliver well behind another's.
LEAD_NS = 250_000_000
#: A plausible message is held back until its topic has a message this many periods newer
#: (or the recording ends); a conflicting message with its stamp withdraws it meanwhile.
HOLD_PERIODS = 20
#: Stamps remembered per topic (written or held), to recognise repetitions and conflicts.
REMEMBER = 4096


@dataclass
class FilterReport:
    """Counts of a :class:`StreamFilter`, per topic."""

    suspect: dict[str, int] = field(default_factory=dict)
    conflicts: dict[str, int] = field(default_factory=dict)
    conflict_stamps: dict[str, list[int]] = field(default_factory=dict)


class StreamFilter:
    """Decides, for a dirty topic, whether a message may be recorded as data.

    Parameters
    ----------
    joint_names : sequence of str
    period_ns : int or None
        Sample period [ns] (None: no grid check, and messages are held by one stamp).
    mode : str
        ``lockstep`` or ``realtime``.
    stop_ns : int
        The run's last stamp [ns], if known (0: not known).
    """

    def __init__(
        self, joint_names: Sequence[str], period_ns: int | None, mode: str, stop_ns: int = 0
    ) -> None:
        self.joints = tuple(joint_names)
        self.period_ns = period_ns
        self.mode = mode
        self.stop_ns = stop_ns
        self._readers = {
            JOINT_STATES: JointStateReader(
                state_names(self.joints),
                JOINT_STATES,
                exact=True,
                optional=applied_names(self.joints),
            )
        }
        self._kind = {JOINT_STATES: 'state', REFERENCE: 'reference'}
        for j in self.joints:
            self._readers[command_topic(j)] = JointStateReader([j], command_topic(j), exact=True)
            self._readers[controller_state_topic(j)] = JointStateReader(
                [f'{j}/{f}' for f, _ in CONTROLLER_STATE_FIELDS],
                controller_state_topic(j),
                exact=True,
            )
            self._kind[command_topic(j)] = 'command'
            self._kind[controller_state_topic(j)] = 'command'
        self.t0_ns: int | None = None
        #: Per topic: stamp -> bytes of the messages written or held (the newest REMEMBER).
        self.known: dict[str, dict[int, bytes | None]] = {}
        #: Per topic: stamp -> bytes held back.
        self.held: dict[str, dict[int, bytes]] = {}
        self._order: dict[str, deque[int]] = {}
        self.newest: dict[str, int] = {}
        self.newest_state = -1
        self.newest_command = -1
        self.ref_t0: int | None = None
        self.report = FilterReport()

    def clean(self, topic: str, stamp: int, data: bytes) -> list[tuple[int, bytes]]:
        """A message of a clean topic: what to write now (the messages held back, then it)."""
        out = self._release(topic, None)
        if self._kind.get(topic) == 'reference':
            try:
                win = decode_window(data)
            except ContractError:
                return out + [(stamp, data)]
            self.ref_t0 = win.t0_ns
            self.known.setdefault(topic, {})[int(win.t0_ns + int(win.tfs_ns[0]))] = bytes(data)
            return out + [(stamp, data)]
        if (
            self.t0_ns is not None
            or self._kind.get(topic) != 'state'
            or self._well_formed(topic, 'state', data)
        ):
            # (a malformed sample written as the graph's own -- a foreign one matched before
            # its node was discovered -- does not set the grid's origin)
            self._note(topic, stamp, data)
        out.append((stamp, data))
        return out

    def dirty(self, topic: str, stamp: int, data: bytes, now_ns: int) -> list[tuple[int, bytes]]:
        """A message of a dirty topic: what to write now (held messages whose time came)."""
        kind = self._kind.get(topic)
        if kind is None:
            return [(stamp, data)]
        if not self._well_formed(topic, kind, data):
            self._suspect(topic)
            return []
        if kind == 'reference':
            return self._window(topic, stamp, data)
        known = self.known.get(topic, {})
        if stamp in known:
            previous = known[stamp]
            if previous is not None and previous != bytes(data):
                self._conflict(topic, stamp)
                known[stamp] = None  # conflicted: nothing more is taken for this stamp
                self.held.get(topic, {}).pop(stamp, None)
            return []
        if not self._plausible(kind, stamp, now_ns):
            self._suspect(topic)
            return []
        self._note(topic, stamp, data)
        self.held.setdefault(topic, {})[stamp] = bytes(data)
        return self._release(topic, self._other(kind) - HOLD_PERIODS * (self.period_ns or 1))

    def _other(self, kind: str) -> int:
        """The newest stamp of the stream that follows this one causally (-1: none yet).

        A sample is answered by commands, a command follows its sample: once the other
        stream is :data:`HOLD_PERIODS` past a held stamp, the graph's own message for it has
        long been published. For a sample that is *every* joint's command stream (the
        oldest of their newest stamps): a spoofed sample that one controller answered before
        it noticed the spoof is not confirmed by that answer alone -- the plant's samples are
        answered by all.
        """
        if kind == 'state':
            return min((self.newest.get(command_topic(j), -1) for j in self.joints), default=-1)
        return self.newest_state

    def _window(self, topic: str, stamp: int, data: bytes) -> list[tuple[int, bytes]]:
        """A reference window: kept unless its start was seen with other bytes (conflict).

        Windows share their header stamp (the trajectory's t0), so they are told apart by
        their start; they are not held back (a window arrives once, ahead of its time).
        """
        win = decode_window(data)
        # the real-time windows held at the first point (before the first sample) give way
        # to the trajectory's t_0 once: not a second trajectory
        if (
            self.ref_t0 is not None
            and win.t0_ns != self.ref_t0
            and self.ref_t0 != T0_NOT_STARTED_NS
        ):
            self._suspect(topic)
            return []
        key = int(win.t0_ns + int(win.tfs_ns[0]))
        known = self.known.setdefault(topic, {})
        if key in known:
            if known[key] != bytes(data):
                self._conflict(topic, key)
            return []
        self.ref_t0 = win.t0_ns
        known[key] = bytes(data)
        return [(stamp, data)]

    def flush(self) -> list[tuple[str, int, bytes]]:
        """The messages still held back at the end of the recording that the run confirms.

        A held sample is written when a command answering it (or a later one) arrived, a held
        command when its sample (or a later one) did; the rest (stamps the run never reached,
        e.g. a spoof running ahead of a run that stopped) is counted as suspect.
        """
        out = []
        for t in sorted(self.held):
            other = self._other(self._kind[t])
            for st, d in sorted(self.held[t].items()):
                if st <= other:
                    out.append((t, st, d))
                else:
                    self._suspect(t)
        self.held.clear()
        return out

    def _release(self, topic: str, upto: int | None) -> list[tuple[int, bytes]]:
        held = self.held.get(topic)
        if not held:
            return []
        ready = sorted(st for st in held if upto is None or st <= upto)
        return [(st, held.pop(st)) for st in ready]

    def _conflict(self, topic: str, stamp: int) -> None:
        self.report.conflicts[topic] = self.report.conflicts.get(topic, 0) + 1
        listed = self.report.conflict_stamps.setdefault(topic, [])
        if len(listed) < MAX_LISTED_CONFLICTS and stamp not in listed:
            listed.append(stamp)

    def _suspect(self, topic: str) -> None:
        self.report.suspect[topic] = self.report.suspect.get(topic, 0) + 1

    def _note(self, topic: str, stamp: int, data: bytes) -> None:
        known = self.known.setdefault(topic, {})
        if stamp not in known:
            order = self._order.setdefault(topic, deque())
            order.append(stamp)
            if len(order) > REMEMBER:  # forget the oldest noted (O(1) per message)
                known.pop(order.popleft(), None)
        known[stamp] = bytes(data)
        self.newest[topic] = max(self.newest.get(topic, stamp), stamp)
        kind = self._kind.get(topic)
        if kind == 'state':
            self.newest_state = max(self.newest_state, stamp)
            if self.t0_ns is None:
                self.t0_ns = stamp
        elif kind == 'command':
            self.newest_command = max(self.newest_command, stamp)

    def _well_formed(self, topic: str, kind: str, data: bytes) -> bool:
        try:
            if kind == 'reference':
                win = decode_window(data)
                return all(j in win.joint_names for j in self.joints)
            self._readers[topic].read(data)
        except ContractError:
            return False
        return True

    def _plausible(self, kind: str, stamp: int, now_ns: int) -> bool:
        if kind == 'reference':
            return True
        if self.stop_ns and stamp > self.stop_ns:
            return False
        if self.period_ns and self.t0_ns is not None and ((stamp - self.t0_ns) % self.period_ns):
            return False
        if kind == 'state':
            if self.mode == 'lockstep' and self.newest_command >= 0:
                return stamp <= self.newest_command + LEAD_NS
            return stamp <= now_ns + MAX_FUTURE_NS
        return self.newest_state >= 0 and stamp <= self.newest_state + LEAD_NS
