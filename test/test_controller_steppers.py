"""The voltage controller's ROS-free run and steppers (fjr_controller.run, .stepping).

A :class:`FakeController` implements the node's I/O primitives with lists; every command is
compared with the law stepped by hand on the same sample and reference.
"""

from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
import pytest

from fjr_controller import stepping
from fjr_controller.law import VoltageLaw
from fjr_controller.params import LAW_PARAMETER_FIELDS, law_params_from_ros
from fjr_controller.run import ControllerRun
from fjr_controller.stepping import LockstepStepper, RealtimeStepper
from fjr_controller.trajectory import window_points
from fjr_hardware.received import ReceivedVoltage
from fjr_msgs_py.cdr import (
    ContractEncoder,
    JointStateReader,
    decode_joint_state,
    encode_joint_state,
)
from fjr_msgs_py.contract import (
    CONTROLLER_STATE_FIELDS,
    ERROR,
    JOINT_STATES,
    OK,
    WARN,
    motor_name,
    state_names,
)
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.reference import ReferenceTrack, encode_window, grid_window
from fjr_sim.scenario import load_scenario

SC = load_scenario('sim1')
JOINT = 'joint2'
JOINTS = list(SC.joint_names)
EPS = SC.control_period
PNS = period_ns(EPS)
TRAJ = SC.trajectory_params()


class FakeController(ControllerRun):
    """A ControllerRun whose I/O goes to lists (the node's attributes set as the node does)."""

    def __init__(
        self,
        mode: str = 'lockstep',
        min_subscribers: int = 0,
        max_age_periods: float = 2.0,
        state_every: int = 1,
    ) -> None:
        self.joint, self.mode, self.controller = JOINT, mode, 'voltage'
        self.eps, self.period_ns = EPS, PNS
        self.p = SC.controller_node(JOINT)
        self._law_fields, self._law_params = LAW_PARAMETER_FIELDS, law_params_from_ros
        self.law = VoltageLaw(SC.law_params(JOINT))
        self.state_every = state_every
        self.last_output = None
        self._enc = ContractEncoder([JOINT], [f for f, _ in CONTROLLER_STATE_FIELDS])
        self._reader = JointStateReader([JOINT, motor_name(JOINT)], JOINT_STATES)
        self.track = ReferenceTrack([JOINT])
        self.rejected = self.steps = self.saturated_steps = 0
        self.received = ReceivedVoltage()
        self.contract_problem = ''
        self._gains_pending = False
        self.gains_changed_at = -1
        self.stop_code = None
        self.stepper = (
            LockstepStepper(self, min_subscribers)
            if mode == 'lockstep'
            else RealtimeStepper(self, max_age_periods)
        )
        self.commands: list[bytes] = []
        self.states: list[bytes] = []
        self.status: list[tuple[int, str, dict[str, Any]]] = []
        self.logs: list[tuple[int, str]] = []
        self.timers: list[Callable[[], None]] = []
        self.subscribers = (9, 9)

    def send_command(self, data: bytes) -> None:
        self.commands.append(data)

    def send_state(self, data: bytes) -> None:
        self.states.append(data)

    def publish_status(self, level: int, message: str, values: dict[str, Any]) -> None:
        self.status.append((level, message, values))

    def log(self, level: int, message: str) -> None:
        self.logs.append((level, message))

    def reject(self, why: str) -> None:
        self.rejected += 1

    def output_subscribers(self) -> tuple[int, int]:
        return self.subscribers

    def start_timer(self, period_s: float, callback: Callable[[], None]) -> Any:
        self.timers.append(callback)
        return callback

    def stop_timer(self, timer: Any) -> None:
        self.timers.remove(timer)


def window(t0: int, count: int = 400) -> tuple[bytes, np.ndarray, np.ndarray]:
    pos, vel = window_points(TRAJ, 0, count, EPS)
    return encode_window(grid_window(t0, JOINTS, 0, PNS, pos, vel)), pos, vel


def sample(stamp: int, rng: np.random.Generator) -> tuple[bytes, np.ndarray]:
    vals = rng.normal(size=(3, 2 * len(JOINTS)))
    return encode_joint_state(stamp, state_names(JOINTS), *vals), vals


def expected_v(
    law: VoltageLaw, vals: np.ndarray, pos: np.ndarray, vel: np.ndarray, k: int, dt: float
) -> float:
    j, m = JOINTS.index(JOINT), len(JOINTS) + JOINTS.index(JOINT)
    return law.step(
        theta_d=pos[k, j],
        theta_d_dot=vel[k, j],
        theta=vals[0, j],
        theta_dot=vals[1, j],
        theta_m=vals[0, m],
        theta_m_dot=vals[1, m],
        i_a=vals[2, m],
        dt=dt,
    ).v


def volts(data: bytes) -> tuple[int, float]:
    stamp, _, _, _, eff = decode_joint_state(data)
    return stamp, float(eff[0])


def test_lockstep_answers_each_sample_once_after_its_reference():
    c = FakeController()
    rng = np.random.default_rng(1)
    law = VoltageLaw(SC.law_params(JOINT))
    data, vals = sample(0, rng)
    c._on_sample(data)  # no reference yet: waits
    assert c.commands == [] and c.stepper.stats() == {'samples_waiting_for_reference': 1}
    ref, pos, vel = window(0)
    c._on_reference(ref)
    expected = [(0, expected_v(law, vals, pos, vel, 0, EPS))]
    for k in range(1, 4):
        data, vals = sample(k * PNS, rng)
        c._on_sample(data)
        expected.append((k * PNS, expected_v(law, vals, pos, vel, k, EPS)))
    assert [volts(b) for b in c.commands] == expected and len(c.states) == 4
    c._on_sample(sample(3 * PNS, rng)[0])  # re-sent: the same answer again
    assert c.commands[-1] == c.commands[-2] and len(c.states) == 4
    c._on_sample(sample(PNS, rng)[0])  # older: ignored
    assert len(c.commands) == 5 and c.rejected == 0 and c.steps == 4


def test_lockstep_first_sample_off_the_grid_is_a_contract_error():
    c = FakeController()
    c._on_reference(window(0)[0])
    c._on_sample(sample(PNS // 2, np.random.default_rng(0))[0])
    assert c.commands == [] and 'first sample rejected' in c.contract_problem
    assert c.status[-1][0] == ERROR and c.logs[-1][0] == ERROR and c.rejected == 1
    c._on_sample(b'\x00\x01\x00\x00junk')  # still before any answer: the same problem
    assert c.rejected == 2 and len(c.status) == 1
    c._on_sample(sample(0, np.random.default_rng(0))[0])
    assert len(c.commands) == 1 and c.contract_problem == ''
    c._on_sample(b'\x00\x01\x00\x00junk')  # after an answer: a rejected input
    assert c.rejected == 3 and c.contract_problem == ''


def test_lockstep_holds_the_first_outputs_until_their_subscribers_match():
    c = FakeController(min_subscribers=2)
    c.subscribers = (1, 1)
    c._on_reference(window(0)[0])
    rng = np.random.default_rng(2)
    c._on_sample(sample(0, rng)[0])
    c._on_sample(sample(PNS, rng)[0])  # a newer output replaces the held command
    assert c.commands == [] and len(c.timers) == 1
    c.timers[0]()  # not matched yet
    assert c.commands == [] and len(c.timers) == 1
    c.subscribers = (2, 1)
    c.timers[0]()
    assert c.timers == [] and [volts(b)[0] for b in c.commands] == [PNS] and len(c.states) == 2
    c._on_sample(sample(2 * PNS, rng)[0])  # from now on at once
    assert len(c.commands) == 2 and len(c.states) == 3


def test_realtime_acts_on_new_samples_with_dt_from_stamps():
    c = FakeController('realtime', max_age_periods=0.0, state_every=2)
    rng = np.random.default_rng(4)
    law = VoltageLaw(SC.law_params(JOINT))
    t0 = time.time_ns() - 50 * PNS
    ref, pos, vel = window(t0, 100)
    c._on_reference(ref)
    expected, last = [], None
    for k in (0, 1, 3, 4, 9):
        data, vals = sample(t0 + k * PNS, rng)
        c._on_sample(data)
        dt = EPS if last is None or k - last == 1 else (k - last) * PNS / 1e9
        expected.append((t0 + k * PNS, expected_v(law, vals, pos, vel, k, dt)))
        last = k
    assert [volts(b) for b in c.commands] == expected
    assert len(c.states) == 3  # every second step
    c._on_sample(sample(t0 + 4 * PNS, rng)[0])  # out of order
    c._on_sample(sample(time.time_ns() + 10**12, rng)[0])  # from the future
    stats = c.stepper.stats()
    assert c.rejected == 2 and stats['unseen_samples'] == 5 and 'latency_p50_ms' in stats


def test_realtime_skips_a_late_sample_and_one_without_reference(monkeypatch):
    # the stepper's clock stands still: a slow machine must not age the first sample
    now = time.time_ns()
    monkeypatch.setattr(
        stepping, 'time', SimpleNamespace(time_ns=lambda: now, monotonic=time.monotonic)
    )
    c = FakeController('realtime')  # 2 periods of age at most
    rng = np.random.default_rng(5)
    c._on_sample(sample(now, rng)[0])  # no reference
    t0 = now - 2 * 10**9  # beyond any transport delay (MAX_FUTURE_NS)
    c._on_reference(window(t0, 2000)[0])
    c._on_sample(sample(t0, rng)[0])  # 2 s old: skipped; and the first sample: said why
    assert c.commands == [] and c.rejected == 0
    assert 'old on arrival' in c.contract_problem and c.status[-1][0] == ERROR
    stats = c.stepper.stats()
    assert stats['skipped_no_reference'] == 1 and stats['skipped_late'] == 1


def test_live_gains_are_checked_applied_and_reported_at_the_next_sample():
    c = FakeController()
    assert c.gains_problem({'kb_hat_v_s_per_rad': -1.0}) is not None
    assert c.gains_problem({'kb_hat_v_s_per_rad': 0.5, 'unrelated': 1}) is None
    c.apply_gains({'unrelated': 1})
    assert c.logs == []
    c.apply_gains({'kb_hat_v_s_per_rad': 0.5})
    assert c.law.params.kb_hat == 0.5 and c.logs[-1][0] == OK
    c._on_reference(window(0)[0])
    c._on_sample(sample(0, np.random.default_rng(6))[0])
    assert c.gains_changed_at == 0 and c.status[-1][2]['gains_changed_at_stamp_ns'] == 0


@pytest.mark.parametrize('rejected, level', [(0, OK), (1, WARN)])
def test_report_level(rejected, level):
    c = FakeController()
    c.rejected = rejected
    c._report()
    assert c.status[-1][:2] == (level, 'running')
    assert c.status[-1][2]['samples_waiting_for_reference'] == 0


@pytest.mark.parametrize('mode, loaded', [('realtime', True), ('lockstep', False)])
def test_real_time_loads_the_law_kernel_at_set_up_lockstep_at_the_first_step(mode, loaded):
    # Real time: a first step that had to load (or compile) the kernel would miss the run's
    # start. Lockstep: the first step waits for it (and the manager's compiled blocks never
    # step the law in Python, so its process needs no Numba).
    from fjr_jit.jit import LazyKernel

    run = ControllerRun()
    run.setup_run(dataclasses.replace(SC.controller_node(JOINT), mode=mode))
    assert isinstance(run.law.kernel, LazyKernel) is not loaded
