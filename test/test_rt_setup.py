"""The real-time set-up of the manager's process and the pacing trace (functional, never timed)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fjr_manager.node_params_gen import ManagerNodeParams
from fjr_rt.process import (
    COMPANION_NICE,
    COMPANION_OFFSET,
    PUBLICATION_MODE_ENV,
    companion_nice,
    companion_priority,
    process_nice,
    publication_env,
)
from fjr_rt.trace import COLUMNS, PacingTrace, summarise

PERIOD = 1_000_000


def _trace(rows: list[dict[str, int]]) -> dict[str, np.ndarray]:
    return {c: np.array([r.get(c, 0) for r in rows], dtype=np.int64) for c in COLUMNS}


def _row(k: int, **kw: int) -> dict[str, int]:
    due = k * PERIOD
    base = {
        'k': k,
        'due': due,
        'start': due,
        'step_end': due + 200_000,
        'step_cpu': 200_000,
        'served': 1,
    }
    base.update(kw)
    base.setdefault('end', base['step_end'] + 10_000)
    return base


def test_the_summary_attributes_each_missed_period_to_its_cause():
    rows = [
        _row(0),
        _row(1),
        # a publish that waited 3 ms off the CPU (a voluntary switch): 3 periods missed
        _row(2, step_end=2 * PERIOD + 3_200_000, step_nvcsw=1),
        _row(6),
        # preempted for 2.5 ms before the step: 2 periods missed
        _row(
            7, start=7 * PERIOD + 2_500_000, step_end=7 * PERIOD + 2_700_000, run_delay=2_500_000
        ),
        _row(10),
        # 1.5 ms gone with no switch and no run-queue delay (the host): 1 missed
        _row(11, step_end=11 * PERIOD + 1_500_000),
        _row(13),
        # woke 1.8 ms late, nothing explains it (a late timer): 1 missed
        _row(14, start=14 * PERIOD + 1_800_000, step_end=14 * PERIOD + 2_000_000),
        _row(16, served=0),
    ]
    s = summarise(_trace(rows), PERIOD)
    assert s['missed_periods'] == 3 + 2 + 1 + 1
    assert s['missed_periods_by_cause'] == {
        'spin_overshoot': 0,
        'gc': 0,
        'late_wake': 1,
        'compute': 0,
        'preempted': 2,
        'blocked': 3,
        'unaccounted': 1,
    }
    assert s['late_steps'] == 4
    assert s['unserved_steps'] == 1


def test_a_trace_saves_what_it_recorded(tmp_path):
    path = tmp_path / 'trace.npz'
    trace = PacingTrace(str(path))
    timed = trace.timed('publish', lambda x: x + 1)
    for k in range(3):
        before = trace.os_now()
        assert timed(k) == k + 1
        trace.step(k, k * PERIOD, k * PERIOD, k * PERIOD + 1, k * PERIOD + 2, 0, before, True)
    trace.save()
    saved = np.load(path)
    assert sorted(saved.files) == sorted(COLUMNS)
    assert saved['k'].tolist() == [0, 1, 2]
    assert (saved['publish'] > 0).all() and (saved['served'] == 1).all()


def test_the_driver_outranks_the_managers_other_threads_and_stays_below_the_loop():
    """An external driver's sample and command are the loop's read and write (critical
    path): above the manager's other threads, below its loop thread (the defaults); the other
    companions stay below those threads."""
    from fjr_bringup.graph import DRIVER_NODE  # the name the driver graph starts it under

    loop = int(str(ManagerNodeParams.spec('realtime.priority').default))
    other = int(str(ManagerNodeParams.spec('realtime.other_threads_priority').default))
    assert other < companion_priority(DRIVER_NODE, other) < loop
    for name in ('trajectory', 'recorder'):
        assert 0 < companion_priority(name, other) < other < companion_priority(DRIVER_NODE, other)
    assert companion_priority(DRIVER_NODE, 98) == 99  # clamped to SCHED_FIFO's range
    # the manager's other threads at normal scheduling: the driver too
    assert companion_priority(DRIVER_NODE, 0) == 0


def test_companions_run_below_the_managers_other_threads():
    assert companion_priority('trajectory', 40) == 40 + COMPANION_OFFSET['trajectory']
    assert companion_priority('recorder', 40) == 40 + COMPANION_OFFSET['recorder']
    assert 0 < companion_priority('recorder', 40) < companion_priority('trajectory', 40) < 40
    assert companion_priority('recorder', 5) == 1  # never 0 (normal) while asked for
    assert companion_priority('trajectory', 0) == 0  # the manager's other threads normal
    assert companion_priority('plant', 40) == 40 + COMPANION_OFFSET['plant']  # a driver, above
    assert companion_priority('controller_manager', 40) == 0


def test_a_companion_at_a_nice_value_is_off_sched_fifo(monkeypatch):
    assert companion_nice('recorder', 40) == 0  # as shipped: SCHED_FIFO
    monkeypatch.setitem(COMPANION_NICE, 'recorder', -10)
    assert companion_priority('recorder', 40) == 0
    assert companion_nice('recorder', 40) == -10
    assert companion_nice('recorder', 0) == 0  # the manager's other threads normal: unchanged
    assert companion_nice('trajectory', 40) == 0
    assert companion_priority('trajectory', 40) == 40 + COMPANION_OFFSET['trajectory']


def test_a_nice_child_and_the_threads_it_creates_run_at_that_nice_value():
    child = (
        'import os, threading\n'
        'out = []\n'
        't = threading.Thread(target=lambda: out.append(os.getpriority(os.PRIO_PROCESS, 0)))\n'
        't.start(); t.join()\n'
        'print(os.getpriority(os.PRIO_PROCESS, 0), out[0])\n'
    )
    mine = os.getpriority(os.PRIO_PROCESS, 0)
    out = subprocess.run(
        [sys.executable, '-c', child],
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=lambda: process_nice(mine + 3),  # raising nice needs no privilege
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(mine + 3)] * 2


def test_asynchronous_publication_unless_the_commands_are_publishes(monkeypatch):
    monkeypatch.delenv(PUBLICATION_MODE_ENV, raising=False)
    assert publication_env(False) == {PUBLICATION_MODE_ENV: 'ASYNCHRONOUS'}
    assert publication_env(True) == {}
    monkeypatch.setenv(PUBLICATION_MODE_ENV, 'SYNCHRONOUS')
    assert publication_env(False) == {}  # the user's choice stands


_CHILD = r"""
import json, os, threading
from fjr_rt.process import other_threads_realtime
ready, stop = threading.Event(), threading.Event()
tid = []
def worker():
    tid.append(threading.get_native_id()); ready.set(); stop.wait()
t = threading.Thread(target=worker); t.start(); ready.wait()
cpus = set(os.sched_getaffinity(0))
said = other_threads_realtime(7, cpus, max(cpus) if len(cpus) > 1 else None)
out = {'said': said, 'policy': os.sched_getscheduler(tid[0]),
       'prio': os.sched_getparam(tid[0]).sched_priority,
       'cpus': sorted(os.sched_getaffinity(tid[0])), 'all': sorted(cpus),
       'me': os.sched_getscheduler(0)}
stop.set(); t.join()
print(json.dumps(out))
"""


def test_the_other_threads_get_sched_fifo_off_the_loops_cpu():
    # in a child: the test process's own threads keep their scheduling
    out = subprocess.run(
        [sys.executable, '-c', _CHILD],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ),
    )
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r['me'] == os.SCHED_OTHER  # the calling (loop) thread is left alone
    if 'refused' in r['said']:
        pytest.skip(f'the OS refuses SCHED_FIFO here: {r["said"]}')
    assert r['policy'] == os.SCHED_FIFO and r['prio'] == 7, r
    if len(r['all']) > 1:
        assert r['cpus'] == r['all'][:-1], r  # not the loop's (last) CPU
    assert 'SCHED_FIFO 7' in r['said']


def test_a_realtime_simplant_warms_its_kernels_without_moving_the_model():
    from fjr_hardware.loader import load_hardware
    from fjr_plant.hardware import SIM_PLANT_PARAMETERS
    from fjr_sim.scenario import load_scenario

    plant = load_scenario('sim1').node_params_for_graph()['plant']
    params = {k: v for k, v in plant.items() if k in SIM_PLANT_PARAMETERS}
    made = {
        mode: load_hardware(
            'fjr/SimPlant',
            joint_names=('joint1', 'joint2', 'joint3'),
            parameters=params,
            control_period_s=0.001,
            mode=mode,
        )
        for mode in ('lockstep', 'realtime')
    }
    for hw in made.values():
        hw.on_configure()
        hw.on_activate()
    rt, lock = made['realtime'].core, made['lockstep'].core
    assert rt.k == lock.k == 0
    np.testing.assert_array_equal(rt.x, lock.x)
    np.testing.assert_array_equal(
        made['realtime'].read(5, PERIOD).theta, made['lockstep'].read(0, PERIOD).theta
    )
