"""Reference windows: ``trajectory_msgs/JointTrajectory`` on ``/reference``, and sampling them.

ROS-free. The trajectory node publishes θd, θ̇d ahead of time as windows of points on the
control grid (point k at ``time_from_start = k · period_ns``, relative to the header stamp
t_0 = the trajectory's start), as ros2_controllers' joint_trajectory_controller receives
them; every consumer samples the windows at a sample's stamp with :class:`ReferenceTrack`.
A stamp on the grid hits a point exactly (so lockstep is bit-identical to the offline
simulator); between points the value is the cubic Hermite interpolation of positions and
velocities, as joint_trajectory_controller does.

The CDR encoder and decoder handle fjr's layout (positions and velocities of every joint,
empty accelerations and effort) with NumPy in one pass per window, and any other
well-formed layout through a slower generic walk.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import struct
from typing import Sequence

import numpy as np

from fjr_msgs_py.errors import ContractError

NS_PER_S = 1_000_000_000
#: The t_0 of real-time windows published before the trajectory has started (before the
#: first sample): the latest instant a ``builtin_interfaces/Time`` holds. Every sample is
#: before it, so a track holding them gives the trajectory's first point (θd(0), θ̇d(0)) at
#: any stamp: a controller answers the first sample with it. The windows stamped with the
#: first sample's stamp replace them (another t_0 starts a new trajectory).
T0_NOT_STARTED_NS = (2**31 - 1) * NS_PER_S + NS_PER_S - 1
_ENCAPSULATION = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
#: Windows and points beyond these sizes are rejected as absurd.
MAX_POINTS = 1_000_000
MAX_JOINTS = 10_000
#: The smallest CDR point: four array counts and a Duration [bytes].
MIN_POINT_BYTES = 24


@dataclass(frozen=True)
class ReferenceWindow:
    """One window of the reference.

    Attributes
    ----------
    t0_ns : int
        Header stamp: the trajectory's start t_0 [ns].
    joint_names : tuple of str, length n
    tfs_ns : ndarray of int64, shape (m,)
        ``time_from_start`` of each point [ns], strictly increasing.
    positions, velocities : ndarray, shape (m, n)
        θd [rad] and θ̇d [rad/s] at each point.
    """

    t0_ns: int
    joint_names: tuple[str, ...]
    tfs_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray

    def __post_init__(self) -> None:
        m = self.tfs_ns.shape[0]
        n = len(self.joint_names)
        if n < 1:
            raise ContractError('reference window: no joints')
        if m < 1 or self.positions.shape != (m, n) or self.velocities.shape != (m, n):
            raise ContractError(
                f'reference window: {m} points, positions '
                f'{self.positions.shape}, velocities {self.velocities.shape} '
                f'for {n} joints'
            )
        if m > 1 and not np.all(np.diff(self.tfs_ns) > 0):
            raise ContractError('reference window: time_from_start not strictly increasing')
        if self.tfs_ns[0] < 0:
            raise ContractError('reference window: negative time_from_start')
        if not (np.all(np.isfinite(self.positions)) and np.all(np.isfinite(self.velocities))):
            raise ContractError('reference window: non-finite value')

    @classmethod
    def trusted(
        cls,
        t0_ns: int,
        joint_names: tuple[str, ...],
        tfs_ns: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray,
    ) -> ReferenceWindow:
        """A window built without the constructor's checks: the caller has made them.

        For windows validated in bulk (:func:`fjr_bag.bag_decode.decode_windows` checks the
        arrays of thousands at once). The caller guarantees what the constructor checks: at
        least one joint; ``tfs_ns`` of shape (m,), m >= 1, non-negative and strictly
        increasing [ns]; ``positions`` [rad] and ``velocities`` [rad/s] of shape (m, n),
        finite. Nothing here detects a window that breaks them: anything not so checked goes
        through ``ReferenceWindow(...)``.
        """
        win = object.__new__(cls)
        values = (t0_ns, joint_names, tfs_ns, positions, velocities)
        for name, value in zip(_WINDOW_FIELDS, values, strict=True):
            object.__setattr__(win, name, value)
        return win

    @property
    def start_ns(self) -> int:
        """Absolute time of the first point [ns]."""
        return self.t0_ns + int(self.tfs_ns[0])

    @property
    def end_ns(self) -> int:
        """Absolute time of the last point [ns]."""
        return self.t0_ns + int(self.tfs_ns[-1])


#: The fields of :class:`ReferenceWindow`, in their order (what :meth:`~ReferenceWindow.trusted`
#: sets).
_WINDOW_FIELDS = tuple(f.name for f in fields(ReferenceWindow))


def grid_window(
    t0_ns: int,
    joint_names: Sequence[str],
    k0: int,
    period: int,
    positions: np.ndarray,
    velocities: np.ndarray,
) -> ReferenceWindow:
    """The window of points k0, k0+1, ... on a grid of ``period`` [ns] from ``t0_ns``."""
    m = positions.shape[0]
    tfs = np.arange(k0, k0 + m, dtype=np.int64) * np.int64(period)
    return ReferenceWindow(
        int(t0_ns),
        tuple(joint_names),
        tfs,
        np.ascontiguousarray(positions, dtype=np.float64),
        np.ascontiguousarray(velocities, dtype=np.float64),
    )


class ReferenceTrack:
    """The windows received so far, sampled at sample stamps.

    Parameters
    ----------
    joint_names : sequence of str
        The joints wanted, in the order wanted (a subset of each window's joints).
    keep : int
        Windows kept; older ones (by start) are dropped.
    """

    def __init__(self, joint_names: Sequence[str], keep: int = 4) -> None:
        self.joint_names = tuple(joint_names)
        self.keep = keep
        self.t0_ns: int | None = None
        self._windows: list[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, win: ReferenceWindow) -> None:
        """Take a window; a window with another t_0 starts a new trajectory (old ones go).

        Raises
        ------
        ContractError
            If the window lacks a wanted joint.
        """
        try:
            idx = [win.joint_names.index(j) for j in self.joint_names]
        except ValueError as exc:
            missing = [j for j in self.joint_names if j not in win.joint_names]
            raise ContractError(
                f'reference window: joint(s) {missing} missing from {list(win.joint_names)}'
            ) from exc
        if win.t0_ns != self.t0_ns:
            self.t0_ns = win.t0_ns
            self._windows.clear()
        entry = (
            int(win.tfs_ns[0]),
            int(win.tfs_ns[-1]),
            win.tfs_ns,
            win.positions[:, idx],
            win.velocities[:, idx],
        )
        self._windows = [w for w in self._windows if w[0] != entry[0]] + [entry]
        self._windows.sort(key=lambda w: w[0])
        del self._windows[: -self.keep]

    def add_many(self, windows: Sequence[ReferenceWindow]) -> None:
        """:meth:`add` each window in turn, in one pass (the same windows held afterwards).

        A window with another t_0 than the one before it discards all before it; of windows
        with the same first point the latest is held; then the ``keep`` latest by first point.
        """
        held: dict[int, tuple[int, int, np.ndarray, np.ndarray, np.ndarray]] = {
            w[0]: w for w in self._windows
        }
        for win in windows:
            try:
                idx = [win.joint_names.index(j) for j in self.joint_names]
            except ValueError:
                self.add(win)  # raises, naming the joints missing
                raise
            if win.t0_ns != self.t0_ns:
                self.t0_ns = win.t0_ns
                held.clear()
            first = int(win.tfs_ns[0])
            held.pop(first, None)
            held[first] = (
                first,
                int(win.tfs_ns[-1]),
                win.tfs_ns,
                win.positions[:, idx],
                win.velocities[:, idx],
            )
        self._windows = sorted(held.values(), key=lambda w: w[0])
        del self._windows[: -self.keep]

    def sample_many(self, stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sample` at many stamps at once, bit for bit.

        Parameters
        ----------
        stamps_ns : ndarray of int64, shape (N,)

        Returns
        -------
        covered : ndarray of bool, shape (N,)
            Where :meth:`sample` gives values (not None).
        theta_d, theta_d_dot : ndarray, shape (covered.sum(), len(joint_names))
            Its values at the covered stamps, in order.
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        n = len(self.joint_names)
        covered = np.zeros(len(stamps), dtype=bool)
        if self.t0_ns is None or not self._windows or not len(stamps):
            return covered, np.zeros((0, n)), np.zeros((0, n))
        tau = stamps - np.int64(self.t0_ns)
        firsts = np.array([w[0] for w in self._windows], dtype=np.int64)
        lasts = np.array([w[1] for w in self._windows], dtype=np.int64)
        # The first window held (by first point) whose last point is at or after tau.
        win = np.searchsorted(np.maximum.accumulate(lasts), tau, side='left')
        inside = win < len(firsts)
        w_in = np.minimum(win, len(firsts) - 1)
        before = inside & (tau < firsts[w_in])
        start = before & (firsts[w_in] == 0) & (tau < 0)  # before the start: the first point
        within = inside & ~before
        covered = start | within
        # Points of every window, concatenated: the index of tau's point in its window.
        sizes = np.array([len(w[2]) for w in self._windows], dtype=np.int64)
        base = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        tfs = np.concatenate([w[2] for w in self._windows]).astype(np.int64)
        pos = np.concatenate([w[3] for w in self._windows]).reshape(-1, n)
        vel = np.concatenate([w[4] for w in self._windows]).reshape(-1, n)
        q = np.flatnonzero(within)
        qw, qtau = w_in[q], tau[q]
        owner = np.repeat(np.arange(len(sizes)), sizes)
        # searchsorted(tfs of window w, tau, 'left'), for every query at once: (window, time)
        # sorted together, a query before a point of equal time.
        keys_w = np.concatenate([owner, qw])
        keys_t = np.concatenate([tfs, qtau])
        is_query = np.concatenate([np.zeros(len(tfs), bool), np.ones(len(q), bool)])
        order = np.lexsort((~is_query, keys_t, keys_w))
        points_before = np.cumsum(~is_query[order])  # points at or before each position
        at = np.empty(len(order), dtype=np.int64)
        at[order] = points_before
        i = at[len(tfs) :]  # global index of the first point >= tau
        exact = tfs[np.minimum(i, len(tfs) - 1)] == qtau
        out_p = np.empty((len(stamps), n))
        out_v = np.empty((len(stamps), n))
        g = i[exact]
        out_p[q[exact]], out_v[q[exact]] = pos[g], vel[g]
        mid = ~exact
        b = i[mid]
        a = b - 1
        p, v = _hermite_many(qtau[mid], tfs[a], tfs[b], pos[a], vel[a], pos[b], vel[b])
        out_p[q[mid]], out_v[q[mid]] = p, v
        s = np.flatnonzero(start)
        out_p[s], out_v[s] = pos[base[w_in[s]]], vel[base[w_in[s]]]
        return covered, out_p[covered], out_v[covered]

    @property
    def end_ns(self) -> int | None:
        """Absolute time of the last point held [ns], None before the first window."""
        if not self._windows or self.t0_ns is None:
            return None
        return self.t0_ns + max(w[1] for w in self._windows)

    def sample(self, stamp_ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        """θd [rad] and θ̇d [rad/s], shape (len(joint_names),) each, at ``stamp_ns``.

        Exactly a point's values when the stamp is on a point; cubic Hermite between two
        points of one window; the first point's values before the trajectory's start.
        None when no window held covers the stamp.
        """
        if self.t0_ns is None:
            return None
        tau = stamp_ns - self.t0_ns
        for first, last, tfs, pos, vel in self._windows:
            if tau > last:
                continue
            if tau < first:
                if first == 0 and tau < 0:
                    return pos[0].copy(), vel[0].copy()
                return None
            i = int(np.searchsorted(tfs, tau))
            if tfs[i] == tau:
                return pos[i].copy(), vel[i].copy()
            return _hermite(
                tau, int(tfs[i - 1]), int(tfs[i]), pos[i - 1], vel[i - 1], pos[i], vel[i]
            )
        return None


def _hermite(
    tau: int, ta: int, tb: int, pa: np.ndarray, va: np.ndarray, pb: np.ndarray, vb: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The cubic Hermite of two points at ``tau`` [ns]: θd and θ̇d, shape of ``pa``.

    Element by element in Python floats: the operations and their order are those of the
    array expressions ``h00 * pa + h10 * h * va + h01 * pb + h11 * h * vb`` (and the slope's),
    so the result is the same bit for bit (``test_hermite_is_the_array_formula_bit_for_bit``),
    without numpy's cost per operation on these few-element arrays (a real-time sample, off
    the grid, takes this path for every controller: 8.6 against 2–3 µs measured here).
    """
    h = (tb - ta) / NS_PER_S
    s = (tau - ta) / (tb - ta)
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    p, v = [], []
    for a, va_, b, vb_ in zip(pa.tolist(), va.tolist(), pb.tolist(), vb.tolist()):
        p.append(h00 * a + h10 * h * va_ + h01 * b + h11 * h * vb_)
        v.append((d00 * a + d10 * h * va_ + d01 * b + d11 * h * vb_) / h)
    return np.array(p), np.array(v)


def _hermite_many(
    tau: np.ndarray,
    ta: np.ndarray,
    tb: np.ndarray,
    pa: np.ndarray,
    va: np.ndarray,
    pb: np.ndarray,
    vb: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_hermite` at many instants: ``tau``, ``ta``, ``tb`` (k,) [ns], points (k, n).

    The same operations in the same order, as array expressions: the same bits.
    """
    h = (tb - ta) / NS_PER_S
    s = (tau - ta) / (tb - ta)
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    p = h00[:, None] * pa + (h10 * h)[:, None] * va + h01[:, None] * pb + (h11 * h)[:, None] * vb
    v = d00[:, None] * pa + (d10 * h)[:, None] * va + d01[:, None] * pb + (d11 * h)[:, None] * vb
    return p, v / h[:, None]


# -- CDR -----------------------------------------------------------------------------------


def _pad(out: bytearray, n: int) -> None:
    rel = len(out) - 4
    out += b'\x00' * ((-rel) % n)


def _head(t0_ns: int, names: Sequence[str]) -> bytearray:
    out = bytearray(_ENCAPSULATION)
    sec, nsec = divmod(t0_ns, NS_PER_S)
    out += _STAMP.pack(sec, nsec)
    out += _U32.pack(1) + b'\x00'  # frame_id ''
    for s in (None, *names):
        _pad(out, 4)
        if s is None:
            out += _U32.pack(len(names))
            continue
        data = s.encode() + b'\x00'
        out += _U32.pack(len(data)) + data
    _pad(out, 4)
    return out


def _point_layout(phase: int, n: int) -> tuple[int, int, int, int]:
    """(stride, offset of positions, offset of velocities, offset of time_from_start).

    Offsets within one point of fjr's layout (n positions, n velocities, no accelerations,
    no effort) starting at 4-aligned ``phase`` (0 or 4 modulo 8 of the CDR body). A point at
    phase 4 is followed by one at phase 0; points at phase 0 keep phase 0. Each velocity
    count sits 8 bytes before the velocity data.
    """
    if phase == 0:  # count, pad 4, data | count, pad 4, data | acc count | eff count | tfs
        return 32 + 16 * n, 8, 16 + 8 * n, 24 + 16 * n
    return 28 + 16 * n, 4, 12 + 8 * n, 20 + 16 * n


def _segments(start: int, m: int, n: int) -> list[tuple[int, int, int]]:
    """``(offset, points, phase)`` runs of uniform layout of m points from ``start``."""
    phase = (start - 4) % 8
    if phase == 0 or m == 1:
        return [(start, m, phase)]
    stride = _point_layout(4, n)[0]
    return [(start, 1, 4), (start + stride, m - 1, 0)]


def encode_window(win: ReferenceWindow) -> bytes:
    """Serialise a window as ``trajectory_msgs/JointTrajectory`` CDR (little endian)."""
    n = len(win.joint_names)
    m = win.tfs_ns.shape[0]
    out = _head(win.t0_ns, win.joint_names)
    out += _U32.pack(m)
    count = np.frombuffer(_U32.pack(n), dtype=np.uint8)
    sec, nsec = np.divmod(win.tfs_ns, NS_PER_S)
    tfs = np.empty((m, 2), dtype='<u4')
    tfs[:, 0] = sec.astype('<i4').view('<u4')
    tfs[:, 1] = nsec
    tfs_b = tfs.view(np.uint8).reshape(m, 8)
    pos_b = win.positions.astype('<f8').view(np.uint8).reshape(m, -1)
    vel_b = win.velocities.astype('<f8').view(np.uint8).reshape(m, -1)
    parts = [bytes(out)]
    i = 0
    for _, cnt, phase in _segments(len(out), m, n):
        stride, o_pos, o_vel, o_tfs = _point_layout(phase, n)
        block = np.zeros((cnt, stride), dtype=np.uint8)
        block[:, 0:4] = count
        block[:, o_pos : o_pos + 8 * n] = pos_b[i : i + cnt]
        block[:, o_vel - 8 : o_vel - 4] = count
        block[:, o_vel : o_vel + 8 * n] = vel_b[i : i + cnt]
        block[:, o_tfs : o_tfs + 8] = tfs_b[i : i + cnt]
        parts.append(block.tobytes())
        i += cnt
    return b''.join(parts)


def _walk_names(mv: memoryview) -> tuple[int, list[str], int]:
    if bytes(mv[:2]) != b'\x00\x01':
        raise ContractError('JointTrajectory: not little-endian plain CDR')
    sec, nsec = _STAMP.unpack_from(mv, 4)
    if sec < 0:
        raise ContractError('JointTrajectory: negative header stamp')
    off = 12
    (flen,) = _U32.unpack_from(mv, off)
    off += 4 + flen
    off = 4 + (off - 4 + 3) // 4 * 4
    (count,) = _U32.unpack_from(mv, off)
    off += 4
    if count > MAX_JOINTS:
        raise ContractError(f'JointTrajectory: absurd joint count {count}')
    names = []
    for _ in range(count):
        off = 4 + (off - 4 + 3) // 4 * 4
        (slen,) = _U32.unpack_from(mv, off)
        if slen < 1 or off + 4 + slen > len(mv):
            raise ContractError('JointTrajectory: truncated joint name')
        names.append(bytes(mv[off + 4 : off + 3 + slen]).decode())
        off += 4 + slen
    off = 4 + (off - 4 + 3) // 4 * 4
    return sec * NS_PER_S + nsec, names, off


def decode_window(data: bytes | memoryview) -> ReferenceWindow:
    """Parse ``trajectory_msgs/JointTrajectory`` CDR into a :class:`ReferenceWindow`.

    Raises
    ------
    ContractError
        If the bytes are not a well-formed JointTrajectory whose points carry one position
        and one velocity per joint.
    """
    mv = memoryview(data)
    try:
        t0, names, off = _walk_names(mv)
        (m,) = _U32.unpack_from(mv, off)
        off += 4
        if not 1 <= m <= MAX_POINTS or m * MIN_POINT_BYTES > len(mv) - off:
            raise ContractError(f'JointTrajectory: {m} points in {len(mv)} bytes')
        if not names:
            raise ContractError('JointTrajectory: no joints')
        if len(set(names)) != len(names):
            raise ContractError(f'JointTrajectory: duplicate joint names {names}')
        n = len(names)
        fast = _decode_fast(mv, off, m, n)
        if fast is not None:
            return ReferenceWindow(t0, tuple(names), *fast)
        return _decode_generic(mv, t0, names, off, m)
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        if isinstance(exc, ContractError):
            raise
        raise ContractError(f'JointTrajectory: malformed CDR ({exc})') from exc


def _decode_fast(
    mv: memoryview, off: int, m: int, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(tfs_ns, positions, velocities) of fjr's uniform layout, or None if it is not that."""
    segs = _segments(off, m, n)
    last_off, last_cnt, last_phase = segs[-1]
    if len(mv) != last_off + last_cnt * _point_layout(last_phase, n)[0]:
        return None
    expect = np.frombuffer(_U32.pack(n) * 2 + _U32.pack(0) * 2, dtype=np.uint8)
    out_tfs, out_pos, out_vel = [], [], []
    for start, cnt, phase in segs:
        stride, o_pos, o_vel, o_tfs = _point_layout(phase, n)
        block = np.frombuffer(mv, dtype=np.uint8, count=cnt * stride, offset=start).reshape(
            cnt, stride
        )
        counts = np.concatenate(
            [block[:, 0:4], block[:, o_vel - 8 : o_vel - 4], block[:, o_tfs - 8 : o_tfs]], axis=1
        )
        if not np.array_equal(counts, np.broadcast_to(expect, counts.shape)):
            return None
        out_pos.append(block[:, o_pos : o_pos + 8 * n].copy().view('<f8').reshape(cnt, n))
        out_vel.append(block[:, o_vel : o_vel + 8 * n].copy().view('<f8').reshape(cnt, n))
        tfs = block[:, o_tfs : o_tfs + 8].copy().view('<u4').reshape(cnt, 2)
        out_tfs.append(
            tfs[:, 0].view('<i4').astype(np.int64) * NS_PER_S + tfs[:, 1].astype(np.int64)
        )
    return (
        np.concatenate(out_tfs),
        np.concatenate(out_pos).astype(np.float64),
        np.concatenate(out_vel).astype(np.float64),
    )


def _decode_generic(
    mv: memoryview, t0: int, names: list[str], off: int, m: int
) -> ReferenceWindow:
    n = len(names)
    pos = np.empty((m, n))
    vel = np.empty((m, n))
    tfs = np.empty(m, dtype=np.int64)
    for i in range(m):
        arrays = []
        for _ in range(4):
            off = 4 + (off - 4 + 3) // 4 * 4
            (cnt,) = _U32.unpack_from(mv, off)
            off += 4
            if cnt:
                off = 4 + (off - 4 + 7) // 8 * 8
            if cnt > MAX_JOINTS or off + 8 * cnt > len(mv):
                raise ContractError('JointTrajectory: truncated point')
            arrays.append(np.frombuffer(mv, dtype='<f8', count=cnt, offset=off))
            off += 8 * cnt
        if arrays[0].size != n or arrays[1].size != n:
            raise ContractError(
                f'JointTrajectory: point {i} has {arrays[0].size} positions '
                f'and {arrays[1].size} velocities for {n} joints'
            )
        pos[i], vel[i] = arrays[0], arrays[1]
        off = 4 + (off - 4 + 3) // 4 * 4
        sec, nsec = _STAMP.unpack_from(mv, off)
        off += 8
        tfs[i] = sec * NS_PER_S + nsec
    return ReferenceWindow(t0, tuple(names), tfs, pos, vel)
