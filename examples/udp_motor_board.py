#!/usr/bin/env python3
"""A user hardware class over real I/O: a "motor board" behind a local UDP socket.

Two halves in one file:

- the **board** (``python examples/udp_motor_board.py --port 0 --model full``): an
  emulator process, standing in for a motor-driver board with encoders and current
  sensors, that serves the protocol below on 127.0.0.1. Its "firmware" integrates either the
  full model (``--model full``: fjr's ``fjr/SimPlant`` of a scenario, sensor model included)
  or a toy (``--model toy``: per joint a geared DC motor on a rigid inertia, explicit Euler).
  It prints ``listening on 127.0.0.1:<port>`` once ready and serves until a BYE or SIGINT;
- the **driver** :class:`UdpMotorBoard`, a :class:`fjr_hardware.interface.HardwareInterface`
  the controller manager loads by configuration::

      fjr run sim1 --composed --hardware examples.udp_motor_board:UdpMotorBoard
          --manager-set hardware.params.port=<port>       (one command line)

  Parameters: ``port`` (required), ``host`` (127.0.0.1), ``deadline_s`` (how long a read or
  write waits for the board's reply before it is a fault, default 1.0).

Protocol (UDP, one datagram each way, little-endian). Every datagram starts with the header
``<4sBIq``: magic ``b'FJRB'``, type, sequence number (u32, echoed by the reply), time [ns]
(i64, the manager's clock). Types:

====  ========  =======================================  ================================
type  name      request body                             reply body
====  ========  =======================================  ================================
1     HELLO     --                                       ``<I`` n, then the joint names,
                                                         UTF-8, comma-separated
2     READ      -- (time: the instant to sample)         ``<q`` stamp [ns], then 6n ``<d``:
                                                         θ, θ̇, θm, θ̇m, Ia, joint torque,
                                                         each n values in joint order
3     WRITE     ``<I`` n, then n ``<d`` voltages [V]     -- (an acknowledgement)
4     ERROR     (reply only)                             UTF-8 message
5     BYE       --                                       -- (the board exits)
====  ========  =======================================  ================================

The board's timing is the hardware interface's (docs/manager.md): ``--mode lockstep``: a
READ at t_k integrates one period with the voltages last written; ``--mode realtime``: a
WRITE takes effect at its time, a READ integrates up to its time.
"""

from __future__ import annotations

import argparse
import socket
import struct
import sys

import numpy as np

from fjr_hardware.interface import (
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    JointSample,
    param_value,
)

MAGIC = b'FJRB'
HEADER = struct.Struct('<4sBIq')
HELLO, READ, WRITE, ERROR, BYE = 1, 2, 3, 4, 5
MAX_DATAGRAM = 65507


# -- the board (emulator) ---------------------------------------------------------------------
class ToyBoard:
    """Per joint a geared DC motor on a rigid inertia (no spring, no gravity), explicit Euler."""

    R, L, KB, KM, J, B, GEAR, LINK = 1.26, 2.5e-4, 0.26, 0.26, 1e-5, 1e-5, 0.01, 0.05
    SUBSTEPS = 10

    def __init__(self, names: tuple[str, ...], eps: float) -> None:
        self.names, self.eps = names, eps
        n = len(names)
        self.i, self.w, self.q = np.zeros(n), np.zeros(n), np.zeros(n)
        self.v = np.zeros(n)
        self.last: int | None = None

    def read(self, time_ns: int, period_ns: int) -> JointSample:
        """Advance by the periods since the last read (at least one), then sample."""
        if self.last is not None and time_ns > self.last:
            h = self.eps / self.SUBSTEPS
            inertia = self.J + self.GEAR**2 * self.LINK
            for _ in range(max(1, round((time_ns - self.last) / period_ns)) * self.SUBSTEPS):
                di = (self.v - self.R * self.i - self.KB * self.w) / self.L
                dw = (self.KM * self.i - self.B * self.w) / inertia
                self.i, self.w, self.q = self.i + h * di, self.w + h * dw, self.q + h * self.w
        if self.last is None or time_ns > self.last:
            self.last = time_ns
        th = self.GEAR * self.q
        return JointSample(
            time_ns,
            th,
            self.GEAR * self.w,
            self.q.copy(),
            self.w.copy(),
            self.i.copy(),
            np.zeros(len(self.names)),
        )

    def write(self, time_ns: int, period_ns: int, voltages: np.ndarray) -> None:
        """Hold ``voltages`` over the next period."""
        self.v = np.array(voltages, dtype=float)


def _full_board(scenario: str, mode: str) -> HardwareInterface:
    from fjr_plant.hardware import SimPlant
    from fjr_sim.scenario import load_scenario

    sc = load_scenario(scenario)
    warm = SimPlant.from_params(sc.plant_params(), sc.control_period)  # load every kernel now
    warm.read(0, 1)
    warm.read(round(sc.control_period * 1e9), 1)
    return SimPlant.from_params(sc.plant_params(), sc.control_period, mode)


def serve(sock: socket.socket, model: object, names: tuple[str, ...], period_ns: int) -> None:
    """Answer requests until BYE (one at a time: a board has one bus)."""
    n = len(names)
    while True:
        data, peer = sock.recvfrom(MAX_DATAGRAM)
        if len(data) < HEADER.size:
            continue
        magic, kind, seq, time_ns = HEADER.unpack_from(data)
        if magic != MAGIC:
            continue
        head = HEADER.pack(MAGIC, kind, seq, time_ns)
        try:
            if kind == HELLO:
                reply = head + struct.pack('<I', n) + ','.join(names).encode()
            elif kind == READ:
                s = model.read(time_ns, period_ns)
                body = np.concatenate(
                    [s.theta, s.theta_dot, s.theta_m, s.theta_m_dot, s.current, s.joint_torque]
                )
                reply = head + struct.pack(f'<q{6 * n}d', s.stamp_ns, *body.tolist())
            elif kind == WRITE:
                (m,) = struct.unpack_from('<I', data, HEADER.size)
                if m != n:
                    raise ValueError(f'WRITE of {m} voltages to a board of {n} motors')
                v = struct.unpack_from(f'<{n}d', data, HEADER.size + 4)
                model.write(time_ns, period_ns, np.array(v))
                reply = head
            elif kind == BYE:
                sock.sendto(head, peer)
                return
            else:
                raise ValueError(f'unknown request type {kind}')
        except Exception as exc:  # noqa: BLE001 - the board reports, the driver decides
            reply = HEADER.pack(MAGIC, ERROR, seq, time_ns) + f'{exc}'.encode()
        sock.sendto(reply, peer)


def board_main(argv: list[str] | None = None) -> int:
    """The emulator process (see the module docstring)."""
    ap = argparse.ArgumentParser(description='A UDP motor board emulator for fjr.')
    ap.add_argument('--port', type=int, default=0, help='UDP port on 127.0.0.1 (0: any)')
    ap.add_argument('--model', choices=('full', 'toy'), default='full')
    ap.add_argument('--scenario', default='sim1', help="full model: the scenario's plant")
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    ap.add_argument('--period', type=float, default=0.001, help='control period [s]')
    ap.add_argument('--joints', default='joint1,joint2,joint3', help='toy model: joints')
    ap.add_argument(
        '--priority',
        type=int,
        default=0,
        help='SCHED_FIFO priority of the board process where the OS allows (0: none)',
    )
    args = ap.parse_args(argv)
    if args.priority:
        import os

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
        except (OSError, AttributeError) as exc:
            print(f'board: no SCHED_FIFO ({exc})', file=sys.stderr)
    if args.model == 'full':
        model = _full_board(args.scenario, args.mode)
        names = tuple(model.info.joint_names)
    else:
        names = tuple(args.joints.split(','))
        model = ToyBoard(names, args.period)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', args.port))
    print(f'listening on 127.0.0.1:{sock.getsockname()[1]}', flush=True)
    try:
        serve(sock, model, names, round(args.period * 1e9))
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
    return 0


# -- the driver (a hardware class of the controller manager) ----------------------------------
class UdpMotorBoard(HardwareInterface):
    """The board above as fjr hardware: each read and write is one request and its reply."""

    def on_init(self, info: HardwareInfo) -> None:
        """Take ``host``, ``port``, ``deadline_s``."""
        super().on_init(info)
        unknown = set(info.parameters) - {'host', 'port', 'deadline_s'}
        if unknown:
            raise ValueError(f'UdpMotorBoard: unknown parameter(s) {sorted(unknown)}')
        if 'port' not in info.parameters:
            raise ValueError('UdpMotorBoard: parameter port is required')
        self.address = (
            str(info.parameters.get('host', '127.0.0.1')),
            int(param_value(info.parameters['port'])),
        )
        self.deadline_s = float(param_value(info.parameters.get('deadline_s', 1.0)))
        self.seq = 0
        self.sock: socket.socket | None = None

    def on_configure(self) -> None:
        """Open the socket and check the board drives exactly our joints."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(self.deadline_s)
        body = self._request(HELLO, 0)
        (n,) = struct.unpack_from('<I', body)
        names = tuple(body[4:].decode().split(',')) if n else ()
        if names != tuple(self.info.joint_names):
            raise ValueError(
                f'UdpMotorBoard: the board at {self.address} drives {list(names)}, '
                f'the manager {list(self.info.joint_names)}'
            )

    def on_cleanup(self) -> None:
        """Close the socket."""
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def _request(self, kind: int, time_ns: int, body: bytes = b'') -> bytes:
        """Send one request, wait for its reply (older replies are dropped) until the deadline."""
        assert self.sock is not None, 'on_configure() first'
        self.seq = (self.seq + 1) & 0xFFFFFFFF
        self.sock.sendto(HEADER.pack(MAGIC, kind, self.seq, time_ns) + body, self.address)
        while True:
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except socket.timeout as exc:
                raise HardwareError(
                    f'UdpMotorBoard: no reply from {self.address} within '
                    f'deadline_s = {self.deadline_s} s'
                ) from exc
            except OSError as exc:  # e.g. nothing listens on the port (ICMP unreachable)
                raise HardwareError(f'UdpMotorBoard: {self.address}: {exc}') from exc
            magic, rkind, seq, _ = HEADER.unpack_from(data)
            if magic != MAGIC or seq != self.seq:
                continue  # a late reply to an earlier request
            if rkind == ERROR:
                raise HardwareError(
                    f'UdpMotorBoard: the board says: '
                    f'{data[HEADER.size :].decode(errors="replace")}'
                )
            return data[HEADER.size :]

    def read(self, time_ns: int, period_ns: int) -> JointSample:
        """One READ: the board's sample of ``time_ns``."""
        n = self.info.n
        body = self._request(READ, time_ns)
        values = struct.unpack_from(f'<q{6 * n}d', body)
        a = np.array(values[1:]).reshape(6, n)
        return JointSample(values[0], a[0], a[1], a[2], a[3], a[4], a[5])

    def write(self, time_ns: int, period_ns: int, voltages: np.ndarray) -> None:
        """One WRITE of the n voltages [V]."""
        n = self.info.n
        self._request(
            WRITE, time_ns, struct.pack(f'<I{n}d', n, *np.asarray(voltages, dtype=float))
        )


if __name__ == '__main__':
    sys.exit(board_main())
