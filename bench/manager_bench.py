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
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

from bench.common import log, rnd
from fjr_bag.bag_read import read_run
from fjr_bringup.graph import run_graph
from fjr_rt.thresholds import THRESHOLDS_OFF as NO_THRESHOLDS
from fjr_sim.metrics import run_metrics
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
UDP_PLUGIN = 'examples.udp_motor_board:UdpMotorBoard'


def _cli_wall(args: list[str], env: dict[str, str]) -> tuple[float, float, int, str]:
    """Run ``fjr ARGS``: (wall [s], CPU of it and its children [s], exit code, stderr tail)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, '-m', 'fjr_bringup.cli', *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    wall = time.monotonic() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
    return wall, cpu, proc.returncode, proc.stderr[-2000:]


def manager_final(run: Any) -> dict[str, str]:
    """The values of the manager's final report in a bag ({} if none)."""
    final = [
        d
        for d in run.diagnostics
        if d['name'] == 'controller_manager' and d['message'].startswith('run complete')
    ]
    return final[-1]['values'] if final else {}


def _f(values: dict[str, str], key: str, digits: int = 4) -> float | None:
    """A number of the final report (None without one: lost, e.g. a recorder far behind)."""
    try:
        return rnd(float(values[key]), digits)
    except (KeyError, ValueError):
        return None


def _lockstep(
    duration: float, root: Path, env: dict[str, str], domain: int, reps: int
) -> dict[str, Any]:
    """The three whole commands, ``reps`` rounds of one after the other (medians)."""
    d = str(duration)
    commands = {
        'simulate': ['simulate', 'sim1', '--duration', d, '--quiet'],
        'manager': [
            'run',
            'sim1',
            '--composed',
            '--duration',
            d,
            '--quiet',
            '--domain-id',
            str(domain),
        ],
        'six_processes': ['run', 'sim1', '--duration', d, '--quiet', '--domain-id', str(domain)],
    }
    runs: dict[str, list[tuple[float, float, int, str]]] = {k: [] for k in commands}
    for r in range(reps):
        for name, args in commands.items():
            log(f'manager lockstep {r + 1}/{reps}: {name}, {duration:g} s')
            runs[name].append(_cli_wall([*args, '--out', str(root / f'{name}{r}')], env))
    out: dict[str, Any] = {
        'duration_s': duration,
        'rounds': reps,
        'method': 'whole commands as subprocesses, one after the other, '
        'alternating; medians; CPU = user + sys of the command '
        'and its children',
    }
    for name, rr in runs.items():
        out[name] = {
            'whole_command_wall_s': rnd(statistics.median(x[0] for x in rr)),
            'whole_command_cpu_s': rnd(statistics.median(x[1] for x in rr)),
            'walls_s': [rnd(x[0]) for x in rr],
            'exit_codes': [x[2] for x in rr],
        }
        if any(x[2] for x in rr):
            out[name]['stderr_tail'] = next(x[3] for x in rr if x[2])
    base = out['simulate']
    for name, key in (
        ('manager', 'ratio_manager_over_simulate'),
        ('six_processes', 'ratio_six_processes_over_simulate'),
    ):
        if not any(out[name]['exit_codes']) and not any(base['exit_codes']):
            out[key] = rnd(out[name]['whole_command_wall_s'] / base['whole_command_wall_s'], 3)
            out[key.replace('ratio_', 'cpu_ratio_')] = rnd(
                out[name]['whole_command_cpu_s'] / base['whole_command_cpu_s'], 3
            )
    if not any(out['manager']['exit_codes']) and not any(base['exit_codes']):
        a, b = root / 'simulate0' / 'bag', root / 'manager0' / 'bag'
        out['manager']['bit_identical_to_simulate'] = _same_loop_messages(a, b)
    return out


def _same_loop_messages(a: Path, b: Path) -> bool:
    """Whether the loop's topics of two bags hold the same messages, byte for byte."""
    from fjr_bag.bag_read import raw_messages
    from fjr_bag.bag_write import loop_topics

    ma, mb = raw_messages(a), raw_messages(b)
    return all(ma.get(t) == mb.get(t) and ma.get(t) for t in loop_topics(read_run(a).joint_names))


def _realtime(
    label: str,
    duration: float,
    root: Path,
    domain: int,
    base: dict[str, Any],
    params: dict[str, Any],
) -> dict[str, Any]:
    log(f'manager real time {label}: {duration:g} s')
    t0 = time.monotonic()
    try:
        res = run_graph(
            load_scenario('sim1'),
            root / f'rt_{label}',
            duration,
            realtime=True,
            composed=True,
            domain_id=domain,
            echo_plant=False,
            manager_params={**NO_THRESHOLDS, **params},
        )
    except Exception as exc:  # noqa: BLE001 - reported in the JSON
        return {
            'error': f'{type(exc).__name__}: {str(exc)[:1500]}',
            'wall_s': rnd(time.monotonic() - t0),
        }
    run = read_run(res.bag)
    v = manager_final(run)
    joints = run_metrics(run)['joints']
    return {
        'wall_s': rnd(res.wall_s),
        'final_report_in_bag': bool(v),
        'samples_in_bag': int(run.t.size),
        'periods': int(v.get('periods', 0)),
        'served_fraction': _f(v, 'served_fraction', 5),
        'served_in_time_fraction': _f(v, 'served_in_time_fraction', 5),
        'missed_periods': int(v.get('missed_periods', 0)),
        'overruns': int(v.get('overruns', 0)),
        'latency_p50_ms': _f(v, 'latency.p50_ms'),
        'latency_p99_ms': _f(v, 'latency.p99_ms'),
        'latency_max_ms': _f(v, 'latency.max_ms'),
        'periodicity_mean_ms': _f(v, 'periodicity.mean_ms'),
        'periodicity_std_ms': _f(v, 'periodicity.std_ms'),
        'execution_time_mean_ms': _f(v, 'execution_time.mean_ms'),
        'execution_time_max_ms': _f(v, 'execution_time.max_ms'),
        'per_joint': {
            j: {
                'max_abs_error_rad': rnd(m['max_abs_error_rad'], 5),
                'max_abs_error_ratio_to_lockstep': rnd(
                    m['max_abs_error_rad'] / base[j]['max_abs_error_rad'], 4
                ),
                'chattering_steps_per_s': rnd(m['chattering_steps_per_s'], 3),
            }
            for j, m in joints.items()
        },
    }


def run(quick: bool, domain: int) -> dict[str, Any]:
    """The ``manager`` section (module docstring)."""
    root = Path(tempfile.mkdtemp(prefix='fjr-bench-manager-'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    lock_s, rt_s = (2.0, 3.0) if quick else (10.0, 20.0)
    out: dict[str, Any] = {
        'root': str(root),
        'lockstep': _lockstep(lock_s, root, env, domain, 1 if quick else 3),
    }
    base = simulate(load_scenario('sim1'), root / 'offline_rt', rt_s, bag=False).metrics['joints']
    rt = {'simplant': _realtime('simplant', rt_s, root, domain, base, {})}
    board = subprocess.Popen(
        [
            sys.executable,
            str(ROOT / 'examples' / 'udp_motor_board.py'),
            '--port',
            '0',
            '--mode',
            'realtime',
            '--priority',
            '40',
        ],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        line = board.stdout.readline()
        port = int(line.rsplit(':', 1)[1]) if line.startswith('listening') else 0
        rt['udp_board'] = (
            _realtime(
                'udp_board',
                rt_s,
                root,
                domain,
                base,
                {'hardware.plugin': UDP_PLUGIN, 'hardware.params.port': port},
            )
            if port
            else {'error': f'board did not start: {line!r}'}
        )
    finally:
        board.terminate()
        board.wait(timeout=30)
    out['realtime'] = {'duration_s': rt_s, **rt}
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m bench.manager_bench [--duration S] [--rounds N]``: the lockstep part alone.

    The three whole commands of the ``manager`` section's ``lockstep`` entry, as JSON on
    stdout (the section itself: ``python -m bench --only manager``).
    """
    import argparse
    import json

    from fjr_bringup.rosenv import lease_domain

    ap = argparse.ArgumentParser(prog='python -m bench.manager_bench', description=main.__doc__)
    ap.add_argument('--duration', type=float, default=10.0, help='simulated seconds per run')
    ap.add_argument('--rounds', type=int, default=3, help='rounds of the three commands')
    args = ap.parse_args(argv)
    lease = lease_domain()
    try:
        root = Path(tempfile.mkdtemp(prefix='fjr-bench-lockstep-'))
        env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id))
        t0 = os.getloadavg()[0]
        res = _lockstep(args.duration, root, env, lease.domain_id, args.rounds)
        res['machine_load_1min'] = [rnd(t0, 2), rnd(os.getloadavg()[0], 2)]
        print(json.dumps(res, indent=1))
    finally:
        lease.release()
    return 0


if __name__ == '__main__':
    sys.exit(main())
