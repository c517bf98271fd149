"""Section ``manager``: the controller manager's targets (issue 20), side by side in one run.

* lockstep, 10 s of sim1: the whole ``fjr run sim1 --composed`` command (the manager with
  fjr/SimPlant, start-up included) and the six-process ``fjr run sim1`` against the whole
  ``fjr simulate sim1`` command, timed as subprocesses one after the other, and
  bit-identity of the manager's bag with simulate's;
* real time at 1 kHz, 20 s: the manager with fjr/SimPlant, and with the UDP motor board of
  ``examples/udp_motor_board.py`` (a user class over real I/O, the board in its own
  process, SCHED_FIFO 40 where allowed): periods served, sample→command latency
  p50/p99/max, missed periods, overruns, periodicity and execution time (the manager's
  final report), per-joint max |e| against the offline (= lockstep) run of the same
  length, and chatter (jumps > 2 V per second, t >= 1 s, from the bag).

The machine may be shared: ``machine_load_during_section`` says how loaded it was.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from bench.common import log, rnd
from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_sim.metrics import run_metrics
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
UDP_PLUGIN = 'examples.udp_motor_board:UdpMotorBoard'
#: The bench reports the figures; thresholds must not end a run early.
NO_THRESHOLDS = {f'thresholds.{k}.error': 0.0
                 for k in ('served_fraction', 'latency_p99_ms', 'chatter_jumps_per_s')}


def _cli_wall(args: list[str], env: dict[str, str]) -> tuple[float, int, str]:
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, '-m', 'fjr_bringup.cli', *args], env=env,
                          capture_output=True, text=True, timeout=1800)
    return time.monotonic() - t0, proc.returncode, proc.stderr[-2000:]


def manager_final(run: Any) -> dict[str, str]:
    """The values of the manager's final report in a bag ({} if none)."""
    final = [d for d in run.diagnostics if d['name'] == 'controller_manager'
             and d['message'].startswith('run complete')]
    return final[-1]['values'] if final else {}


def _f(values: dict[str, str], key: str, digits: int = 4) -> float:
    return rnd(float(values.get(key, 'nan')), digits)


def _lockstep(duration: float, root: Path, env: dict[str, str], domain: int) -> dict[str, Any]:
    out: dict[str, Any] = {'duration_s': duration}
    log(f'manager lockstep: fjr simulate sim1 --duration {duration:g}')
    wall, code, err = _cli_wall(['simulate', 'sim1', '--duration', str(duration), '--out',
                                 str(root / 'simulate'), '--quiet'], env)
    out['simulate'] = {'whole_command_wall_s': rnd(wall), 'exit_code': code}
    log(f'manager lockstep: fjr run sim1 --composed --duration {duration:g}')
    wall, code, err2 = _cli_wall(['run', 'sim1', '--composed', '--duration', str(duration),
                                  '--out', str(root / 'manager'), '--domain-id', str(domain),
                                  '--quiet'], env)
    out['manager'] = {'whole_command_wall_s': rnd(wall), 'exit_code': code}
    log(f'manager lockstep: fjr run sim1 --duration {duration:g} (six processes)')
    wall6, code6, _ = _cli_wall(['run', 'sim1', '--duration', str(duration), '--out',
                                 str(root / 'six'), '--domain-id', str(domain), '--quiet'], env)
    out['six_processes'] = {'whole_command_wall_s': rnd(wall6), 'exit_code': code6}
    if code6 == 0:
        out['ratio_six_processes_over_simulate'] = rnd(wall6 / out['simulate'][
            'whole_command_wall_s'], 3)
    if code == 0 and out['simulate']['exit_code'] == 0:
        a, b = read_run(root / 'simulate' / 'bag'), read_run(root / 'manager' / 'bag')
        out['manager']['bit_identical_to_simulate'] = bool(all(
            np.array_equal(getattr(a, f), getattr(b, f))
            for f in ('theta', 'theta_m', 'current', 'voltage')))
        out['ratio_manager_over_simulate'] = rnd(
            out['manager']['whole_command_wall_s'] / out['simulate']['whole_command_wall_s'], 3)
    else:
        out['stderr_tail'] = (err + err2)[-2000:]
    return out


def _realtime(label: str, duration: float, root: Path, domain: int,
              base: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    log(f'manager real time {label}: {duration:g} s')
    t0 = time.monotonic()
    try:
        res = run_graph(load_scenario('sim1'), root / f'rt_{label}', duration, realtime=True,
                        composed=True, domain_id=domain, echo_plant=False,
                        manager_params={**NO_THRESHOLDS, **params})
    except Exception as exc:  # noqa: BLE001 - reported in the JSON
        return {'error': f'{type(exc).__name__}: {str(exc)[:1500]}',
                'wall_s': rnd(time.monotonic() - t0)}
    run = read_run(res.bag)
    v = manager_final(run)
    joints = run_metrics(run)['joints']
    return {
        'wall_s': rnd(res.wall_s), 'periods': int(v.get('periods', 0)),
        'served_fraction': _f(v, 'served_fraction', 5),
        'served_in_time_fraction': _f(v, 'served_in_time_fraction', 5),
        'missed_periods': int(v.get('missed_periods', 0)), 'overruns': int(v.get('overruns', 0)),
        'latency_p50_ms': _f(v, 'latency.p50_ms'), 'latency_p99_ms': _f(v, 'latency.p99_ms'),
        'latency_max_ms': _f(v, 'latency.max_ms'),
        'periodicity_mean_ms': _f(v, 'periodicity.mean_ms'),
        'periodicity_std_ms': _f(v, 'periodicity.std_ms'),
        'execution_time_mean_ms': _f(v, 'execution_time.mean_ms'),
        'execution_time_max_ms': _f(v, 'execution_time.max_ms'),
        'per_joint': {j: {'max_abs_error_rad': rnd(m['max_abs_error_rad'], 5),
                          'max_abs_error_ratio_to_lockstep': rnd(
                              m['max_abs_error_rad'] / base[j]['max_abs_error_rad'], 4),
                          'chattering_steps_per_s': rnd(m['chattering_steps_per_s'], 3)}
                      for j, m in joints.items()}}


def run(quick: bool, domain: int) -> dict[str, Any]:
    """The ``manager`` section (module docstring)."""
    root = Path(tempfile.mkdtemp(prefix='fjr-bench-manager-'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    lock_s, rt_s = (2.0, 3.0) if quick else (10.0, 20.0)
    out: dict[str, Any] = {'root': str(root), 'lockstep': _lockstep(lock_s, root, env, domain)}
    base = simulate(load_scenario('sim1'), root / 'offline_rt', rt_s, bag=False).metrics['joints']
    rt = {'simplant': _realtime('simplant', rt_s, root, domain, base, {})}
    board = subprocess.Popen([sys.executable, str(ROOT / 'examples' / 'udp_motor_board.py'),
                              '--port', '0', '--mode', 'realtime', '--priority', '40'],
                             stdout=subprocess.PIPE,
                             text=True, env=env)
    try:
        line = board.stdout.readline()
        port = int(line.rsplit(':', 1)[1]) if line.startswith('listening') else 0
        rt['udp_board'] = (_realtime('udp_board', rt_s, root, domain, base,
                                     {'hardware.plugin': UDP_PLUGIN, 'hardware.params.port': port})
                           if port else {'error': f'board did not start: {line!r}'})
    finally:
        board.terminate()
        board.wait(timeout=30)
    out['realtime'] = {'duration_s': rt_s, **rt}
    return out
