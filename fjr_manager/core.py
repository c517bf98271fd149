"""What the controller manager does with its loop, without ROS: steps, faults, the end.

:class:`ManagerCore` is the manager's behaviour (docs/manager.md) on top of the
:class:`~fjr_manager.loop.ControlLoop`: the lockstep and real-time step, the reference
timeout, faults and ``on_fault``, the emergency-stop bookkeeping, the end of a run and its
verdict, the statistics reported, and the loop's own record at the source
(:class:`~fjr_msgs_py.loop_record.StepRecord`, handed to a sink a block at a time). The node
(:class:`fjr_manager.node.ControllerManager`) builds it and supplies what needs ROS, by
overriding the hooks :meth:`publish_clock`, :meth:`publish_step`, :meth:`publish_report`,
:meth:`log`, :meth:`await_acks` and :meth:`refresh_live`.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

from fjr_hardware.interface import HardwareInterface
from fjr_manager.loop import ControlLoop, StepResult
from fjr_manager.node_params_gen import ManagerNodeParams
from fjr_msgs_py.contract import ERROR
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard import FINAL_REPORT_ACK_S
from fjr_msgs_py.loop_record import LoopBlock, StepRecord
from fjr_robot.errors import PlantDivergedError
from fjr_rt.thresholds import Thresholds, ending, verdict


class ManagerCore:
    """The manager's loop behaviour; set up by :meth:`setup_core` (module docstring).

    Attributes
    ----------
    k : int
        Lockstep: the next step; real time: the last sample's grid index.
    finished : (int, str) or None
        The exit code and final message once the run ended.
    holding : (int, str) or None
        ``on_fault = hold``: the fault's code and message while 0 V is held.
    """

    loop: ControlLoop
    controllers: Sequence[Any]
    names: list[str]
    p: ManagerNodeParams

    def setup_core(self, hardware: HardwareInterface) -> None:
        """The loop around ``hardware`` and the state (from :attr:`p`, :attr:`controllers`)."""
        p = self.p
        self.mode, self.eps = p.mode, p.control_period_s
        self.period_ns = period_ns(self.eps)
        rt = self.mode == 'realtime'
        self.loop = ControlLoop(
            hardware,
            self.controllers,
            period_ns=self.period_ns,
            eps=self.eps,
            hold_unanswered=rt,
            clock_ns=self.now_ns if rt else None,
            command_timeout_ns=round(p.realtime.command_timeout_s * 1e9) if rt else 0,
            jump_v=p.thresholds.chatter_jump_v,
            deadline_ns=round(p.fault_detection.io_deadline_s * 1e9) if rt else 0,
            frozen_periods=p.fault_detection.frozen_periods,
            hold_faulty_joints=p.on_fault == 'hold_joint',
            on_controller_fault=p.on_controller_fault,
            on_watchdog=self.on_watchdog,
        )
        self.n_steps = round(p.duration_s / self.eps) if p.duration_s > 0 else 0
        self.plugin, self.thresholds = hardware.info.plugin, Thresholds.of(p.thresholds)
        self.k = 0
        self.t0_ns: int | None = None
        self.started = False
        self.finished: tuple[int, str] | None = None
        self.holding: tuple[int, str] | None = None
        self.wall0 = time.monotonic()
        self.mono0_ns, self.ros0_ns = time.monotonic_ns(), time.time_ns()
        self.cpu0 = time.process_time()
        self._waiting_since = 0.0
        self._clock_sent = False
        self._stopped = False
        self._held_reported = 0
        self._estop_stamps = [-1, -1]  # the last sample stamp before the trigger, the reset
        self._answers = [0] * len(self.names)
        self._last_report = self.wall0
        self.record: StepRecord | None = None
        self._sink: Callable[[LoopBlock], None] | None = None
        self._compiled: Any = None  # fjr_bringup.manager_blocks.CompiledBlocks (a floor above)
        self.compiled_steps = 0
        self._awaited = -1  # the step whose reference a compiled block awaits

    # -- hooks (the node's) -----------------------------------------------------------------
    def publish_clock(self, stamp_ns: int) -> None:
        """Lockstep: ``/clock`` before sample ``stamp_ns`` is read."""

    def publish_step(self, res: StepResult, zero: list[bool] | None) -> None:
        """After a write: the step's messages (``zero``: the joints forced to 0 V)."""

    def publish_report(self, level: int, message: str, values: dict[str, Any]) -> None:
        """The status on ``/diagnostics``."""

    def log(self, error: bool, message: str) -> None:
        """A log line (ERROR or INFO)."""

    def await_acks(self, timeout_s: float) -> None:
        """At the end: wait until the subscribers acknowledged what was published."""

    def refresh_live(self) -> None:
        """Once a slice: which live tools listen (lockstep with a record sink)."""

    def listened_to(self) -> bool:
        """Whether a live tool subscribes to a loop topic (then every step publishes)."""
        return True

    def reference_hint(self) -> str:
        """Why no reference has come, as far as the graph says (the node asks it)."""
        return 'is the trajectory node running?'

    # -- the loop's own record ----------------------------------------------------------------
    def record_to(self, sink: Callable[[LoopBlock], None]) -> None:
        """Lockstep: hand every step's data to ``sink`` a block at a time (the bag writer).

        The blocks go before every report and at the end, so a report follows the steps
        it covers.
        """
        if self.mode != 'lockstep':
            raise ValueError('the record at the source is for lockstep runs')
        self.record, self._sink = StepRecord(len(self.names)), sink
        self.refresh_live()

    def use_compiled_blocks(self, blocks: Any) -> None:
        """Lockstep: run blocks of steps in the compiled loop where the run allows it.

        ``blocks``: a :class:`fjr_bringup.manager_blocks.CompiledBlocks` for this manager
        (``fjr run --composed`` makes it), or None: every step one by one.
        """
        self._compiled = blocks

    def step_block(self) -> bool | None:
        """Lockstep: a block of steps in the compiled loop; False when none can be run.

        Only while a step could do nothing but the plain step (:mod:`fjr_bringup.manager_blocks`);
        the block ends where the reference received ends. None: the next step's reference
        has not arrived (as :meth:`step` awaits it, without reading the sample yet).
        """
        cb, loop = self._compiled, self.loop
        if (
            cb is None
            or cb.failed
            or not self.started
            or self.finished is not None
            or self.holding is not None
            or self._sink is None
            or loop.sample is not None
            or loop.estop.engaged
            or loop.held
            or loop.fault is not None
            or loop._repeating
            or loop.hold_unanswered
        ):
            return False
        pns, k0 = self.period_ns, self.k
        last = (k0 - 1) * pns if k0 else None
        if (
            loop.last_used != [last] * len(self.names)
            or loop.steps != k0
            or self.listened_to()
            or any(c.stop_code is not None or c._gains_pending for c in self.controllers)
        ):
            return False
        k1 = cb.references(k0, self.n_steps + 1, pns)
        if k1 == k0:
            self._block_awaits(k0)
            return None
        self._awaited = -1
        t0 = time.perf_counter_ns()
        if not cb.run(loop, k0, k1):
            return False
        every = self.p.lockstep.clock_every_n
        for k in range(-(-k0 // every) * every, k1, every):  # what the steps would publish
            self.publish_clock(k * pns)
        self.flush_record()
        assert self._sink is not None
        self._sink(cb.block(k0, k1, pns))
        cb.account(loop, k0, k1, pns, time.perf_counter_ns() - t0)
        self._answers = [a + k1 - k0 for a in self._answers]
        self.compiled_steps += k1 - k0
        self.k = k1 - 1
        self._stepped()
        return True

    def _block_awaits(self, k0: int) -> None:
        """No reference for step k0 yet: ``/clock`` of k0 once, and the reference timeout."""
        if self._awaited != k0:
            self._awaited, self._waiting_since = k0, time.monotonic()
            self.publish_clock(k0 * self.period_ns)
        stamp = k0 * self.period_ns
        self._awaiting_reference(
            [j for j, c in zip(self.names, self.controllers) if c.reference(stamp) is None]
        )

    def flush_record(self) -> None:
        """Hand the steps recorded so far to the sink (also after a fault, at a signal)."""
        if self.record is not None and self._sink is not None:
            block = self.record.take()
            if block is not None:
                self._sink(block)

    def _record_step(self, res: StepResult, zero: list[bool] | None) -> None:
        assert self.record is not None
        stamp = res.sample.stamp_ns
        index = stamp // self.period_ns
        commanded, states = [], []
        for j, c in enumerate(self.controllers):
            forced = zero is not None and zero[j]
            commanded.append(forced or res.answered[j])
            every = c.state_every
            states.append(
                c.last_output
                if res.answered[j] and not forced and every and index % every == 0
                else None
            )
        self.record.add(index, res.sample, res.voltages, commanded, states)
        if self.record.full:
            self.flush_record()

    # -- one step --------------------------------------------------------------------------
    def now_ns(self) -> int:
        """The manager's real-time clock [ns]: the ROS system clock at the start, then steady."""
        return self.ros0_ns + time.monotonic_ns() - self.mono0_ns

    def start_when_ready(self, short: Sequence[str]) -> bool:
        """Step 0 goes when no topic is ``short`` of subscribers; exit 5 after the timeout.

        Real time: it also waits (at most ``realtime.reference_wait_s``) until every hosted
        controller holds a reference window, so the first sample is answered. The runner
        asks again after each executor callback (``spin_once`` returns when one ran), so the
        window's arrival is the trigger; the clock is read only while a window is missing,
        to bound the wait.
        """
        if (
            not short
            and self.mode == 'realtime'
            and any(c.track.t0_ns is None for c in self.controllers)
            and time.monotonic() - self.wall0 < self.p.realtime.reference_wait_s
        ):
            return False
        if not short:
            self.mark_started()
            return True
        timeout = self.p.lockstep.startup_timeout_s
        if time.monotonic() - self.wall0 > timeout:
            self.finish(
                ExitCode.NOT_READY,
                f'not ready after lockstep.startup_timeout_s = '
                f'{timeout} s: too few subscribers on {", ".join(short)}',
                ERROR,
            )
        return False

    def mark_started(self) -> None:
        """Step 0 may go: the hardware is activated, the clocks start."""
        self.loop.hardware.on_activate()
        self.started, self.wall0 = True, time.monotonic()
        self.mono0_ns, self.ros0_ns = time.monotonic_ns(), time.time_ns()
        self.cpu0 = time.process_time()

    def step(self, period: int = 0) -> bool:
        """One step (lockstep: False while a reference window is awaited); publishes it.

        Real time: ``period`` is the index of the period the runner woke up for; the
        hardware reads the instant it began, ``ros0_ns + period · ε``, and writes now.
        """
        loop = self.loop
        if self.holding is not None:
            return False  # on_fault = hold: 0 V written, nothing stepped until stopped
        if any(c.stop_code is not None for c in self.controllers):
            self.finish(
                ExitCode.FOREIGN_PUBLISHER,
                'a hosted controller stopped (foreign publisher)',
                ERROR,
            )
            return False
        try:
            if self.mode == 'lockstep':
                if loop.sample is None:
                    stamp = self.k * self.period_ns
                    self._clock_sent = self.k % self.p.lockstep.clock_every_n == 0
                    if self._clock_sent:
                        self.publish_clock(stamp)
                    loop.read(stamp)
                    self._waiting_since = time.monotonic()
                if not loop.update():
                    if not self._clock_sent:  # the trajectory node may need it
                        self._clock_sent = True
                        self.publish_clock(self.k * self.period_ns)
                    return self._awaiting_reference()
                assert loop.sample is not None
                res = loop.write(loop.sample.stamp_ns)
            else:
                loop.read(self.ros0_ns + period * self.period_ns)
                loop.update()
                res = loop.write(self.now_ns())
                if self.t0_ns is None:
                    self.t0_ns = res.sample.stamp_ns
                self.k = round((res.sample.stamp_ns - self.t0_ns) / self.period_ns)
        except Exception as exc:  # noqa: BLE001 - every fault ends the run at 0 V
            self._fault(exc)
            return False
        if len(loop.held) > self._held_reported:  # on_controller_fault = hold_joint
            self._held_reported = len(loop.held)
            said = '; '.join(loop.held.values())
            self.log(True, said)
            self.report(ERROR, said)
        zero = loop.forced_zero() if loop.held or loop.estop.engaged else None
        if self.record is not None:
            self._record_step(res, zero)
        self.publish_step(res, zero)
        if self.mode == 'lockstep':
            self._stepped()
        elif self.n_steps and self.k >= self.n_steps:
            self.finish_realtime()
        return True

    def _stepped(self) -> None:
        """Lockstep: step ``k`` done; the next, or the end of the run after the last."""
        loop = self.loop
        self.k += 1
        if self.n_steps and self.k > self.n_steps and loop.held:
            self.finish(self._held_code(), 'run complete; ' + '; '.join(loop.held.values()), ERROR)
        elif self.n_steps and self.k > self.n_steps:
            self.finish(
                0,
                f'run complete: {self.n_steps * self.eps:.6f} s simulated in '
                f'{time.monotonic() - self.wall0:.2f} s wall '
                f'({time.process_time() - self.cpu0:.2f} s CPU of the process)',
            )

    def answer_index(self, j: int, stamp: int) -> int:
        """The controller-state index of joint j's answer to ``stamp`` (counts real time)."""
        index = stamp // self.period_ns if self.mode == 'lockstep' else self._answers[j]
        self._answers[j] += 1
        return index

    def _awaiting_reference(self, missing: list[str] | None = None) -> bool:
        """Lockstep: the step awaits ``missing`` joints' reference; its timeout (exit 4)."""
        if time.monotonic() - self._waiting_since > self.p.lockstep.reference_timeout_s:
            if missing is None:
                missing = [j for j, a in zip(self.names, self.loop.answered) if not a]
            self.finish(
                ExitCode.NO_COMMAND,
                f'no reference for {", ".join(missing)} at step '
                f'{self.k} within lockstep.reference_timeout_s = '
                f'{self.p.lockstep.reference_timeout_s} s ({self.reference_hint()})',
                ERROR,
            )
        return False

    # -- faults ------------------------------------------------------------------------------
    def _fault(self, exc: Exception) -> None:
        """A fault in the step: end the run, or (on_fault = hold) hold 0 V and wait."""
        loop = self.loop
        kind = loop.fault_kind
        code = (
            ExitCode.DIVERGED
            if isinstance(exc, PlantDivergedError)
            else ExitCode.CONTROLLER_FAULT
            if kind.startswith('controller')
            else ExitCode.HARDWARE_FAULT
        )
        what = f'{loop.fault or exc}'
        if code == ExitCode.HARDWARE_FAULT and self.p.on_fault == 'hold':
            self.holding = (code, what)
            what += '; 0 V on every motor, holding (on_fault = hold) until stopped'
            self.log(True, what)
            self.report(ERROR, what)
            return
        self.finish(code, what + '; run stopped', ERROR)

    def on_watchdog(self, what: str) -> None:
        """The I/O watchdog's thread: a hardware call blocks past the deadline (0 V sent)."""
        self.log(True, what)
        self.report(ERROR, what)

    def emergency_stop(self) -> tuple[bool, str]:
        """``~/emergency_stop``: 0 V on every motor now and in every period, latched."""
        engaged = self.loop.estop.engaged
        ok, message = self.loop.emergency_stop()
        if not engaged:
            self._estop_stamps[0] = self.loop.stats_last_stamp()
            self.log(True, message)
            self.report(ERROR, message)
        return ok, message

    def reset_emergency_stop(self) -> tuple[bool, str]:
        """``~/reset``: release the emergency stop; the controllers answer again."""
        ok, message = self.loop.reset_emergency_stop()
        if ok:
            self._estop_stamps[1] = self.loop.stats_last_stamp()
            self.log(False, message)
            self.report(0, message)
        return ok, message

    # -- the end -----------------------------------------------------------------------------
    def finish_realtime(self) -> None:
        """End a real-time run: its statistics against the error thresholds."""
        s = self.loop.stats
        summary = (
            f'run complete: {self.k * self.eps:.3f} s at real time, {s.served} of '
            f'{s.periods} periods served, {s.missed} missed'
        )
        if self.loop.held:
            self.finish(
                self._held_code(), summary + '; ' + '; '.join(self.loop.held.values()), ERROR
            )
        else:
            self.finish(*ending(summary, s.values(), self.thresholds))

    def _held_code(self) -> int:
        """The exit code of a run with held joints: 7 if a hardware fault held one, else 10."""
        return ExitCode.HARDWARE_FAULT if self.loop.held_hardware else ExitCode.CONTROLLER_FAULT

    def finish(self, code: int, message: str, level: int = 0) -> None:
        """End the run: 0 V on every motor (deactivate), the final report, the exit code."""
        if self.finished is not None:
            return
        self.finished = (code, message)
        self.loop.close()
        message += ''.join(f'; {problem}' for problem in self.stop_hardware())
        message += '; 0 V on every motor'
        self.report(level, message)
        self.await_acks(FINAL_REPORT_ACK_S)
        self.log(code != 0, message)

    def stop_hardware(self) -> list[str]:
        """0 V on every motor and the hardware released, once; what went wrong (texts).

        Started without a fault: ``on_deactivate`` (0 V), then ``on_cleanup``; a failing
        deactivate is a fault (:attr:`ControlLoop.fault`, returned). After a fault, whose 0 V
        is written already (``on_error`` or a 0 V write), the same two calls release the
        hardware (its port, socket or driver node); what they raise then is returned for the
        final message, not a new fault. Never activated (the run ended before step 0):
        ``on_cleanup`` only.
        """
        if self._stopped:
            return []
        self._stopped = True
        if self.started and self.loop.fault is None:
            try:
                self.loop.deactivate()
            except Exception:  # noqa: BLE001 - the fault is in loop.fault
                return [str(self.loop.fault)]
            return []
        return self.loop.release(deactivate=self.started)

    def on_shutdown(self) -> None:
        """Stopped from outside (a signal): 0 V on every motor and a final report."""
        if self.holding is not None:
            self.finish(self.holding[0], self.holding[1] + '; held 0 V until stopped', ERROR)
        self.finish(0, 'stopped')

    # -- reports -----------------------------------------------------------------------------
    def report(self, level: int, message: str, stats: dict | None = None) -> None:
        """The loop statistics on ``/diagnostics`` (docs/manager.md); None: the whole run's.

        The steps recorded so far go to the record's sink first.
        """
        self.flush_record()
        loop = self.loop
        values: dict[str, Any] = {
            'hardware': self.plugin,
            'fault': loop.fault or '-',
            'fault_kind': loop.fault_kind or '-',
            'fault_joints': ','.join(loop.fault_joints) or '-',
            'held_joints': ','.join(loop.held) or '-',
            **loop.estop.status(),
            'emergency_stop_after_stamp_ns': self._estop_stamps[0],
            'emergency_stop_reset_after_stamp_ns': self._estop_stamps[1],
            'sim_time_s': self.k * self.eps,
            'wall_time_s': time.monotonic() - self.wall0,
            'compiled_steps': self.compiled_steps,
            **(stats or loop.stats.values()),
        }
        self.publish_report(level, message, values)

    def progress(self) -> None:
        """After each slice of steps: the record to its sink; the statistics too.

        The statistics (and their threshold level) every ``progress_period_s``.
        """
        if self.record is not None:
            self.flush_record()
            self.refresh_live()
        now = time.monotonic()
        if now - self._last_report < self.p.progress_period_s or self.finished:
            return
        self._last_report = now
        stats = self.loop.stats.values(since_last=True)
        level, crossed = verdict(stats, self.thresholds) if self.mode == 'realtime' else (0, [])
        said = '; '.join(crossed) or 'running'
        faults = [*self.loop.held.values()]
        if self.holding is not None:
            faults.insert(0, self.holding[1] + '; holding 0 V (on_fault = hold)')
        if self.loop.estop.engaged:
            faults.insert(
                0,
                f'emergency stop engaged since step {self.loop.estop.stop_step}: '
                '0 V on every motor',
            )
        if faults:
            level, said = ERROR, '; '.join(faults + [said])
        self.report(level, said, stats)
        line = f't = {self.k * self.eps:.3f} s, {now - self.wall0:.1f} s wall'
        if self.mode == 'realtime':  # the vital statistics, for a person and for bench.soak
            line += (
                f'; served {stats["served_periods"]} of {stats["periods"]} periods, '
                f'{stats["missed_periods"]} missed; latency p99 '
                f'{float(stats["latency.p99_ms"]):.3f} ms since the last report'
            )
        self.log(False, line)
