"""Fast CDR encoding and decoding of the contract's ``sensor_msgs/JointState`` and ``Clock``.

ROS-free and allocation-light: a JointState of fixed names and array lengths always has the
same layout, so :class:`JointStateLayout` computes the byte offsets once and each message is a
copy of a template with the stamp and the float64 arrays written in. The bytes are exactly
what rosbags' and rclpy's serialisers produce (XCDR1, little endian; tested), so they can be
published raw with rclpy (``Publisher.publish(bytes)``) and written to a bag as they are.
"""

from __future__ import annotations

from functools import lru_cache
import math
import struct
from typing import Protocol, Sequence

import numpy as np

from fjr_msgs_py.convert import NS_PER_S
from fjr_msgs_py.errors import ContractError

#: CDR encapsulation header: plain CDR, little endian.
ENCAPSULATION = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) // n * n


def _string(out: bytearray, s: str) -> None:
    data = s.encode() + b'\x00'
    out += b'\x00' * (_align(len(out) - 4, 4) - (len(out) - 4))
    out += _U32.pack(len(data)) + data


class JointStateLayout:
    """Byte layout of a JointState with given names and array lengths (frame_id empty).

    Parameters
    ----------
    names : sequence of str
    n_position, n_velocity, n_effort : int
        Lengths of the three float64 arrays (each 0 or len(names) in the contract).
    """

    def __init__(
        self, names: Sequence[str], n_position: int, n_velocity: int, n_effort: int
    ) -> None:
        out = bytearray(ENCAPSULATION)
        out += b'\x00' * 8  # stamp
        _string(out, '')  # frame_id
        out += b'\x00' * (_align(len(out) - 4, 4) - (len(out) - 4))
        out += _U32.pack(len(names))
        for s in names:
            _string(out, s)
        self.offsets: list[int] = []
        self.lengths = (n_position, n_velocity, n_effort)
        for count in self.lengths:
            out += b'\x00' * (_align(len(out) - 4, 4) - (len(out) - 4))
            out += _U32.pack(count)
            if count:
                out += b'\x00' * (_align(len(out) - 4, 8) - (len(out) - 4))
            self.offsets.append(len(out))
            out += b'\x00' * (8 * count)
        self.template = bytes(out)
        self.names = tuple(names)
        self._packers = [
            (off, count, struct.Struct(f'<{count}d'))
            for off, count in zip(self.offsets, self.lengths)
        ]

    def encode(
        self,
        stamp_ns: int,
        position: Sequence[float] = (),
        velocity: Sequence[float] = (),
        effort: Sequence[float] = (),
    ) -> bytes:
        """Serialised JointState [CDR bytes]; arrays must have the layout's lengths."""
        buf = bytearray(self.template)
        sec, nsec = divmod(stamp_ns, NS_PER_S)
        _STAMP.pack_into(buf, 4, sec, nsec)
        for (off, count, packer), arr in zip(self._packers, (position, velocity, effort)):
            if count:
                if len(arr) != count:
                    raise ContractError(f'expected {count} values, got {len(arr)}')
                packer.pack_into(buf, off, *arr)
        return bytes(buf)

    def encode_many(
        self,
        stamps_ns: np.ndarray,
        position: np.ndarray | None = None,
        velocity: np.ndarray | None = None,
        effort: np.ndarray | None = None,
    ) -> np.ndarray:
        """Many messages at once: row i is ``encode(stamps_ns[i], position[i], …)``, bit for bit.

        Parameters
        ----------
        stamps_ns : ndarray, shape (N,), int
            Header stamps [ns], >= 0.
        position, velocity, effort : ndarray, shape (N, k), optional
            The arrays, k as the layout's lengths (None for an empty one).

        Returns
        -------
        ndarray, shape (N, len(template)), uint8
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        if stamps.size and stamps.min() < 0:
            raise ContractError('encode_many: negative stamp')
        out = np.tile(np.frombuffer(self.template, dtype=np.uint8), (stamps.size, 1))
        sec, nsec = np.divmod(stamps, NS_PER_S)
        out[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(-1, 4)
        out[:, 8:12] = nsec.astype('<u4').view(np.uint8).reshape(-1, 4)
        for (off, count, _), arr in zip(self._packers, (position, velocity, effort)):
            if not count:
                continue
            a = np.ascontiguousarray(arr, dtype='<f8')
            if a.shape != (stamps.size, count):
                raise ContractError(
                    f'encode_many: expected shape ({stamps.size}, {count}), got {a.shape}'
                )
            out[:, off : off + 8 * count] = a.view(np.uint8).reshape(stamps.size, 8 * count)
        return out


@lru_cache(maxsize=256)
def joint_state_layout(
    names: tuple[str, ...], n_position: int, n_velocity: int, n_effort: int
) -> JointStateLayout:
    """Cached :class:`JointStateLayout`."""
    return JointStateLayout(names, n_position, n_velocity, n_effort)


def encode_joint_state(
    stamp_ns: int,
    names: Sequence[str],
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> bytes:
    """Serialise a JointState (empty frame_id) to CDR bytes."""
    layout = joint_state_layout(tuple(names), len(position), len(velocity), len(effort))
    return layout.encode(stamp_ns, position, velocity, effort)


def encode_clock(stamp_ns: int) -> bytes:
    """Serialise a ``rosgraph_msgs/Clock`` to CDR bytes."""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    return ENCAPSULATION + _STAMP.pack(sec, nsec)


def _parse_joint_state(mv: memoryview) -> tuple[int, int, list[str], list[tuple[int, int]]]:
    """Walk a JointState's CDR: ``(sec, nanosec, names, [(offset, length)] * 3)``.

    The three pairs give the byte offset and element count of position, velocity and effort.

    Raises
    ------
    ContractError
        If the bytes are not a well-formed little-endian CDR JointState.
    """
    try:
        if bytes(mv[:2]) != b'\x00\x01':
            raise ContractError('JointState: not little-endian plain CDR')
        sec, nsec = _STAMP.unpack_from(mv, 4)
        off = 12
        (flen,) = _U32.unpack_from(mv, off)
        off += 4 + flen
        off = 4 + _align(off - 4, 4)
        (count,) = _U32.unpack_from(mv, off)
        off += 4
        if count > 10_000:
            raise ContractError(f'JointState: absurd name count {count}')
        names = []
        for _ in range(count):
            off = 4 + _align(off - 4, 4)
            (slen,) = _U32.unpack_from(mv, off)
            if slen < 1 or off + 4 + slen > len(mv):
                raise ContractError('JointState: truncated name')
            names.append(bytes(mv[off + 4 : off + 3 + slen]).decode())
            off += 4 + slen
        layout = []
        for _ in range(3):
            off = 4 + _align(off - 4, 4)
            (n,) = _U32.unpack_from(mv, off)
            off += 4
            if n:
                off = 4 + _align(off - 4, 8)
            if off + 8 * n > len(mv):
                raise ContractError('JointState: truncated array')
            layout.append((off, n))
            off += 8 * n
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        raise ContractError(f'JointState: malformed CDR ({exc})') from exc
    if sec < 0:
        raise ContractError('JointState: negative stamp')
    return sec, nsec, names, layout


def decode_joint_state(
    data: bytes | memoryview,
) -> tuple[int, list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Parse CDR bytes of a JointState.

    Returns
    -------
    stamp_ns : int
    names : list of str
    position, velocity, effort : ndarray, shape (k,) each, float64 (read-only views copied)

    Raises
    ------
    ContractError
        If the bytes are not a well-formed little-endian CDR JointState.
    """
    mv = memoryview(data)
    sec, nsec, names, layout = _parse_joint_state(mv)
    pos, vel, eff = (
        np.frombuffer(mv, dtype='<f8', count=n, offset=off).copy() for off, n in layout
    )
    return sec * NS_PER_S + nsec, names, pos, vel, eff


class DecodedJointState:
    """A decoded JointState with the field names of the message (for ``read_joint_state``)."""

    __slots__ = ('stamp_ns', 'name', 'position', 'velocity', 'effort')

    def __init__(self, data: bytes | memoryview) -> None:
        (self.stamp_ns, self.name, self.position, self.velocity, self.effort) = decode_joint_state(
            data
        )


class StateSample(Protocol):
    """What :meth:`ContractEncoder.state` reads (``fjr_hardware.interface.JointSample`` is one)."""

    @property
    def theta(self) -> np.ndarray:
        """Joint angles [rad], shape (n,)."""

    @property
    def theta_dot(self) -> np.ndarray:
        """Joint velocities [rad/s], shape (n,)."""

    @property
    def theta_m(self) -> np.ndarray:
        """Rotor angles [rad], shape (n,)."""

    @property
    def theta_m_dot(self) -> np.ndarray:
        """Rotor velocities [rad/s], shape (n,)."""

    @property
    def joint_torque(self) -> np.ndarray:
        """Transmitted joint torques [N m], shape (n,)."""

    @property
    def current(self) -> np.ndarray:
        """Armature currents [A], shape (n,)."""


class AppliedRecordLike(Protocol):
    """What :meth:`ContractEncoder.state` reads of ``fjr_hardware.interface.AppliedVoltage``."""

    @property
    def volt_seconds(self) -> np.ndarray:
        """∫ v dt [V s] since the driver's sample 0, shape (n,)."""

    @property
    def volts(self) -> np.ndarray:
        """The voltage [V] in force at the sample's instant, shape (n,)."""

    @property
    def since_ns(self) -> np.ndarray:
        """When it took effect [ns], shape (n,)."""


class ContractEncoder:
    """CDR bytes of every message of one control step, shared by the nodes and the simulator.

    Parameters
    ----------
    joint_names : sequence of str
    state_fields : sequence of str
        Names of the controller-state fields (``contract.CONTROLLER_STATE_FIELDS``).
    """

    def __init__(self, joint_names: Sequence[str], state_fields: Sequence[str]) -> None:
        from fjr_msgs_py.contract import state_names

        names = tuple(joint_names)
        self.names = names
        self._state = joint_state_layout(
            tuple(state_names(names)), 2 * len(names), 2 * len(names), 2 * len(names)
        )
        self._state_applied: JointStateLayout | None = None  # built at its first use
        self._fields = tuple(state_fields)
        self._cmd = {j: joint_state_layout((j,), 0, 0, 1) for j in names}
        self._cs = {
            j: joint_state_layout(tuple(f'{j}/{f}' for f in self._fields), len(self._fields), 0, 0)
            for j in names
        }

    def state(
        self, stamp_ns: int, sample: StateSample, applied: AppliedRecordLike | None = None
    ) -> bytes:
        """``/joint_states`` of a ``JointSample``: the joints, then their motors.

        Then, with ``applied`` (default: the sample's own ``applied`` attribute, if it has
        one and it is not None), the ``<joint>_applied`` entries
        (:func:`fjr_msgs_py.contract.applied_entries`); without, the bytes are the same as
        before the entries existed.
        """
        from fjr_msgs_py.contract import applied_entries, applied_names

        s = sample
        pos = s.theta.tolist() + s.theta_m.tolist()
        vel = s.theta_dot.tolist() + s.theta_m_dot.tolist()
        eff = s.joint_torque.tolist() + s.current.tolist()
        if applied is None:
            applied = getattr(sample, 'applied', None)
        if applied is None:
            return self._state.encode(stamp_ns, pos, vel, eff)
        if self._state_applied is None:
            n = len(self.names)
            names = (*self._state.names, *applied_names(self.names))
            self._state_applied = joint_state_layout(names, 3 * n, 3 * n, 3 * n)
        a_pos, a_vel, a_eff = applied_entries(
            stamp_ns, applied.volt_seconds, applied.volts, applied.since_ns
        )
        return self._state_applied.encode(stamp_ns, pos + a_pos, vel + a_vel, eff + a_eff)

    def command(self, joint: str, stamp_ns: int, v: float) -> bytes:
        """``/<joint>/voltage_command``: v [V] in effort."""
        return self._cmd[joint].encode(stamp_ns, (), (), (v,))

    def controller_state(self, joint: str, stamp_ns: int, out: object) -> bytes:
        """``/<joint>/controller_state`` from a ``LawOutput``."""
        return self._cs[joint].encode(stamp_ns, [float(getattr(out, f)) for f in self._fields])

    def states(self, stamps_ns: np.ndarray, x: np.ndarray, joint_torque: np.ndarray) -> np.ndarray:
        """Many ``/joint_states`` rows (uint8, shape (N, size)) from plant states.

        ``x`` has shape (N, 5n) ([θ, θ̇, θm, θ̇m, Ia] blocks), ``joint_torque`` (N, n).
        """
        n = len(self.names)
        return self._state.encode_many(
            stamps_ns,
            np.hstack([x[:, :n], x[:, 2 * n : 3 * n]]),
            np.hstack([x[:, n : 2 * n], x[:, 3 * n : 4 * n]]),
            np.hstack([joint_torque, x[:, 4 * n : 5 * n]]),
        )

    def commands(self, joint: str, stamps_ns: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Many ``/<joint>/voltage_command`` rows from voltages ``v`` (shape (N,))."""
        return self._cmd[joint].encode_many(stamps_ns, effort=np.reshape(v, (-1, 1)))

    def controller_states(
        self, joint: str, stamps_ns: np.ndarray, values: np.ndarray
    ) -> np.ndarray:
        """Many ``/<joint>/controller_state`` rows; ``values`` (N, F) in the fields' order."""
        return self._cs[joint].encode_many(stamps_ns, position=values)


class JointStateReader:
    """Reads chosen entries of JointState CDR messages, fast for a repeated layout.

    Parameters
    ----------
    wanted : sequence of str
        Entry names to read, in the order wanted.
    topic : str
        Used in error messages.
    exact : bool
        The message must name exactly ``wanted``, in that order (a command names its joint),
        or ``wanted`` then ``optional``.
    optional : sequence of str
        Entries read too when the message has every one of them (all or none: some but not
        all is a ``ContractError``), appended to the arrays after ``wanted``;
        :attr:`has_optional` says whether the last message read had them.

    Notes
    -----
    The first message of a layout is walked in full (:func:`decode_joint_state`) and every
    name and length check applies; a later message whose bytes outside the stamp and the
    float arrays equal that first one's has the same layout, so its values are read at the
    known offsets. Every value read is checked finite either way.
    """

    def __init__(
        self,
        wanted: Sequence[str],
        topic: str = 'JointState',
        exact: bool = False,
        optional: Sequence[str] = (),
    ) -> None:
        self.wanted = tuple(wanted)
        self.optional = tuple(optional)
        self.topic = topic
        self.exact = exact
        #: Whether the last message read had the ``optional`` entries.
        self.has_optional = False
        self._size = -1
        self._fixed: list[tuple[int, int, bytes]] = []
        self._slices: list[tuple[int, struct.Struct | None, list[int]]] = []
        self._nan = np.zeros(0)

    def read(self, data: bytes | memoryview) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """``(stamp_ns, position, velocity, effort)`` of the wanted entries (each (k,)).

        Then the ``optional`` ones when the message has them (:attr:`has_optional`). An array
        the message leaves empty reads as NaN.

        Raises
        ------
        ContractError
            Malformed CDR, a wanted name missing or duplicated, a wrong array length, or a
            non-finite value.
        """
        mv = memoryview(data)
        if len(mv) == self._size and all(mv[a:b] == ref for a, b, ref in self._fixed):
            sec, nsec = _STAMP.unpack_from(mv, 4)
            if sec < 0:
                raise ContractError(f'{self.topic}: negative stamp')
            out = []
            for off, packer, idx in self._slices:
                if packer is None:
                    out.append(self._nan)
                    continue
                vals = packer.unpack_from(mv, off)
                picked = [vals[i] for i in idx]
                if not all(map(math.isfinite, picked)):
                    raise ContractError(f'{self.topic}: non-finite value')
                out.append(np.array(picked))
            return sec * NS_PER_S + nsec, out[0], out[1], out[2]
        return self._learn(mv)

    def _learn(self, mv: memoryview) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        sec, nsec, names, layout = _parse_joint_state(mv)
        if len(set(names)) != len(names):
            raise ContractError(f'{self.topic}: duplicate joint names {names}')
        present = [j for j in self.optional if j in names]
        if present and len(present) != len(self.optional):
            missing = [j for j in self.optional if j not in names]
            raise ContractError(
                f'{self.topic}: {missing} missing from {names} (optional entries '
                f'{list(self.optional)}: all or none)'
            )
        wanted = self.wanted + (self.optional if present else ())
        if self.exact and tuple(names) != wanted:
            raise ContractError(f'{self.topic}: expected name {list(wanted)}, got {names}')
        try:
            idx = [names.index(j) for j in wanted]
        except ValueError as exc:
            missing = [j for j in wanted if j not in names]
            raise ContractError(f'{self.topic}: joint(s) {missing} missing from {names}') from exc
        slices = []
        out = []
        for off, count in layout:
            if count == 0:
                out.append(np.full(len(idx), np.nan))
            elif count != len(names):
                raise ContractError(f'{self.topic}: {count} values for {len(names)} names')
            else:
                vals = np.frombuffer(mv, dtype='<f8', count=count, offset=off)[idx]
                if not np.all(np.isfinite(vals)):
                    raise ContractError(f'{self.topic}: non-finite value')
                out.append(vals)
            slices.append((off, struct.Struct(f'<{count}d') if count else None, idx))
        # Every byte but the stamp and the float arrays identifies the layout.
        fixed, pos = [(0, 4, bytes(mv[0:4]))], 12  # encapsulation, then all but stamp/floats
        for off, count in layout:
            if count:
                fixed.append((pos, off, bytes(mv[pos:off])))
                pos = off + 8 * count
        fixed.append((pos, len(mv), bytes(mv[pos:])))
        self._size, self._fixed, self._slices = len(mv), fixed, slices
        self._nan = np.full(len(idx), np.nan)
        self.has_optional = bool(present)
        return sec * NS_PER_S + nsec, out[0], out[1], out[2]


def decode_joint_states(
    datas: Sequence[bytes | memoryview],
) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray, np.ndarray] | None:
    """Parse many JointState CDR messages of one layout (same names and array sizes) at once.

    Parameters
    ----------
    datas : sequence of bytes, length N >= 1

    Returns
    -------
    tuple or None
        ``(stamps_ns (N,) int64, names, position (N, a), velocity (N, b), effort (N, c))``,
        or None when the messages do not share one layout (decode them one by one then).

    Raises
    ------
    ContractError
        If the first message is not a well-formed little-endian CDR JointState.
    """
    _, _, names, layout = _parse_joint_state(memoryview(datas[0]))
    size = len(datas[0])
    if any(len(d) != size for d in datas):
        return None
    buf = np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(len(datas), size)
    fixed = np.ones(size, dtype=bool)  # bytes every message of this layout shares
    fixed[4:12] = False
    for off, n in layout:
        fixed[off : off + 8 * n] = False
    if not np.array_equal(buf[:, fixed], np.broadcast_to(buf[0, fixed], buf[:, fixed].shape)):
        return None
    sec = buf[:, 4:8].copy().view('<i4').ravel().astype(np.int64)
    nsec = buf[:, 8:12].copy().view('<u4').ravel().astype(np.int64)
    if np.any(sec < 0):
        raise ContractError('JointState: negative stamp')
    arrays = [
        buf[:, off : off + 8 * n].copy().view('<f8').reshape(len(datas), n) for off, n in layout
    ]
    return sec * NS_PER_S + nsec, names, arrays[0], arrays[1], arrays[2]
