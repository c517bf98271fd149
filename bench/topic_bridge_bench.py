"""fjr/TopicBridge against ``examples/hardware_driver.py`` in its own process, real time.

``python -m bench.topic_bridge_bench [--quick] [--no-fifo] [--rounds N]`` prints one JSON
document: the driver's sample→command latency (command arrival at the driver minus its
sample's publication, on the driver's steady clock) and the fraction of samples answered,
(1) when this process answers every sample through the bridge's ``read``/``write`` in a loop
(a damping law), (2) with the controller manager (``fjr/TopicBridge``, Sim 1's controllers
hosted, its default real-time settings; once also without SCHED_FIFO and CPU pinning) and the
trajectory node, each in a process of its own; each in both command modes, interleaved in
rounds (round r: per joint then combined, the next round the other order): one
``/<joint>/voltage_command`` per joint (the default) and one combined ``sensor_msgs/JointState``
per answer (the bridge's ``joint_commands_topic`` = :data:`COMBINED`, the example's
``--joint-commands-topic``); and, in the same run, the inter-process ping-pong round trip
(``bench.pingpong``, EventsExecutor) just before and just after. The issue-20 target: p99
sample→command <= 1.5x the ping-pong p99 -- a ratio per mode (its rounds' mean p99 over the
ping-pongs' mean p99; of every command, as the target says, and also of each complete
answer's last command); ``bench/targets.json`` judges the better mode and shows both. Also a
lockstep run: steps per second through the bridge. The driver, the trajectory node and both
ping-pong processes run at SCHED_FIFO :data:`COMPANION_PRIORITY` off the last CPU where the
OS allows (as ``fjr run --realtime --composed`` starts its companions; ``--no-fifo``: normal
priority), the manager with its defaults (loop FIFO 50 on the last CPU, its other threads
40). Figures on a shared machine are noisy: compare the ratio, not the values.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Any

from bench.common import log, manager_counts, print_on_a_domain, stop_processes
from fjr_rt.process import off_loop_cpus, process_realtime

DRIVER = Path(__file__).resolve().parents[1] / 'examples' / 'hardware_driver.py'
JOINTS = ('joint1', 'joint2', 'joint3')
PERIOD_S = 0.001
#: Real time: the driver runs this much [s] longer than the manager (see manager_run).
DRIVER_EXTRA_S = 10.0
#: Damping gain of the bench's stand-in law [V s/rad]: v = -K_DAMP * θ̇m (keeps the toy still).
K_DAMP = 0.01
#: The combined command topic of the second mode ('' = the per-joint topics).
COMBINED = '/joint_commands'
#: The two command modes, by their label in the JSON document.
MODES = {'per_joint': '', 'combined': COMBINED}


#: SCHED_FIFO priority of the driver, the trajectory node and both ping-pong processes (as
#: `fjr run --realtime --composed` starts its companions, fjr_rt/process.py), off the
#: manager loop's CPU; 0: normal scheduling (``--no-fifo``).
COMPANION_PRIORITY = 30


def _companion() -> None:
    """In a child before exec: :data:`COMPANION_PRIORITY` (where the OS allows)."""
    if COMPANION_PRIORITY > 0:
        process_realtime(COMPANION_PRIORITY, _OFF_LOOP)


_OFF_LOOP = off_loop_cpus()


def pingpong(n: int) -> dict[str, Any]:
    """One ``bench.pingpong`` run between two processes (EventsExecutor), its JSON line."""
    out = subprocess.run(
        [sys.executable, '-m', 'bench.pingpong', '--executor', 'events', '--n', str(n)],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ),
        preexec_fn=_companion,
    )
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
    if not lines:
        raise RuntimeError(f'bench.pingpong failed: {out.stderr[-2000:]}')
    return json.loads(lines[-1])


def _commands_option(commands: str) -> list[str]:
    """The example driver's option for the command mode ``commands`` ('' = per joint)."""
    return ['--joint-commands-topic', commands] if commands else []


def bridge_run(mode: str, duration: float, commands: str = '') -> dict[str, Any]:
    """The example driver in its own process, answered through a TopicBridge here.

    ``commands``: the bridge's ``joint_commands_topic`` ('' = one command per joint).
    """
    import numpy as np
    import rclpy
    from rclpy.context import Context

    from fjr_hardware.interface import HardwareError, HardwareInfo
    from fjr_hardware.topic_bridge import PLUGIN, TopicBridge

    proc = subprocess.Popen(
        [
            sys.executable,
            str(DRIVER),
            '--mode',
            mode,
            '--duration',
            str(duration),
            '--wait-for',
            'topic_bridge',
            *_commands_option(commands),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
        preexec_fn=_companion,
    )
    ctx = Context()
    rclpy.init(context=ctx)
    hw = TopicBridge()
    hw.attach(ctx)
    hw.on_init(
        HardwareInfo(
            name='bench',
            plugin=PLUGIN,
            joint_names=JOINTS,
            parameters={'realtime.sample_timeout_s': '1.0', 'joint_commands_topic': commands},
            control_period_s=PERIOD_S,
            mode=mode,
        )
    )
    steps = 0
    ended = ''
    try:
        hw.on_configure()
        hw.on_activate()
        t_first = None
        k = 0
        while True:
            try:
                s = hw.read(
                    k * round(PERIOD_S * 1e9) if mode == 'lockstep' else time.time_ns(),
                    round(PERIOD_S * 1e9),
                )
            except HardwareError as exc:  # the driver finished and fell silent
                ended = str(exc)
                break
            t_first = t_first or time.monotonic()
            hw.write(0, 0, -K_DAMP * np.asarray(s.theta_m_dot))
            steps += 1
            k += 1
            if mode == 'lockstep' and k > round(duration / PERIOD_S):
                break
        wall = time.monotonic() - (t_first or time.monotonic())
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        hw.on_cleanup()
        ctx.try_shutdown()
    lines = [ln for ln in out.splitlines() if ln.startswith('{')]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f'driver exited {proc.returncode}: {err[-2000:]}')
    summary = json.loads(lines[-1])
    res: dict[str, Any] = {
        'mode': mode,
        'commands': commands or 'per joint',
        'duration_s': duration,
        'steps_answered': steps,
        'published': summary['published'],
        'received': summary['received'],
        'unknown_stamps': summary['unknown_stamps'],
        'bridge': hw.stats(),
        'ended_by': ended[:200],
    }
    if mode == 'realtime':
        res['answered_fraction'] = round(
            min(summary['received'].values()) / max(1, summary['published']), 4
        )
        res['sample_to_command_ms'] = summary['latency']
        res['sample_to_answer_ms'] = summary['answer_latency']  # every joint's command there
    else:
        res['steps_per_s'] = round(steps / wall, 1) if wall > 0 else None
        res['round_trip_ms'] = summary['round_trip']
    return res


def manager_params(out_dir: Path, mode: str, duration: float, **manager: Any) -> Path:
    """A params file for trajectory + controller manager with ``fjr/TopicBridge`` (Sim 1).

    No recorder: the commands' only reader is the driver (``min_command_subscribers`` 0);
    the real-time thresholds off (0); ``manager`` adds or overrides manager parameters.
    """
    from fjr_sim.scenario import load_scenario, write_params_file

    params = load_scenario('sim1').node_params_for_graph()
    params.pop('plant')
    params['trajectory'].update(mode=mode)
    params['controller_manager'] = {
        'mode': mode,
        'duration_s': duration,
        'joint_names': list(JOINTS),
        'hardware.plugin': 'fjr/TopicBridge',
        'lockstep.min_command_subscribers': 0,
        **{
            f'thresholds.{k}.{lv}': 0.0
            for k in ('served_fraction', 'latency_p99_ms', 'chatter_jumps_per_s')
            for lv in ('warn', 'error')
        },
        **manager,
    }
    return write_params_file(params, out_dir / 'params.yaml')


def manager_run(duration: float, commands: str = '', **manager: Any) -> dict[str, Any]:
    """Real time: trajectory, controller manager (TopicBridge) and the example driver.

    ``commands``: the bridge's ``joint_commands_topic`` and the driver's option ('' = per
    joint; combined: the hosted controllers publish the per-joint commands after the write).

    The manager runs ``duration`` from the first sample it reads, the driver
    :data:`DRIVER_EXTRA_S` longer from its own start (which comes first: the driver starts
    once the bridge and the trajectory node subscribe, the manager's loop once its
    controllers are loaded and the recorder matched, seconds later on a loaded machine), so
    the manager never sees it fall silent; answered = the fewest commands of a joint / the
    manager's periods (its final log line).
    """
    import tempfile

    out = Path(tempfile.mkdtemp(prefix='fjr-bridge-bench-'))
    pfile = manager_params(
        out,
        'realtime',
        duration,
        **{
            'hardware.params.realtime.sample_timeout_s': 1.0,
            'hardware.params.joint_commands_topic': commands,
            **manager,
        },
    )
    procs = [
        subprocess.Popen(
            [sys.executable, '-m', module, '--ros-args', '--params-file', str(pfile)],
            stdout=open(out / f'{name}.log', 'w'),
            stderr=subprocess.STDOUT,
            env=dict(os.environ),
            preexec_fn=_companion if name == 'trajectory' else None,
        )
        for name, module in (
            ('trajectory', 'fjr_controller.trajectory_node'),
            ('manager', 'fjr_manager.node'),
        )
    ]
    try:
        drv = subprocess.run(
            [
                sys.executable,
                str(DRIVER),
                '--mode',
                'realtime',
                '--duration',
                str(duration + DRIVER_EXTRA_S),
                '--wait-for',
                'topic_bridge,trajectory',
                *_commands_option(commands),
            ],
            capture_output=True,
            text=True,
            timeout=600,
            env=dict(os.environ),
            preexec_fn=_companion,
        )
        manager_code = procs[1].wait(120)
    finally:
        stop_processes(procs)
    lines = [ln for ln in drv.stdout.splitlines() if ln.startswith('{')]
    if drv.returncode != 0 or not lines:
        raise RuntimeError(f'driver exited {drv.returncode}: {drv.stderr[-2000:]}')
    summary = json.loads(lines[-1])
    text = (out / 'manager.log').read_text(errors='replace')
    log_tail = text.strip().splitlines()[-1:]
    counts = manager_counts(text)
    periods = counts['periods'] if counts else round(duration / PERIOD_S)
    return {
        'commands': commands or 'per joint',
        'duration_s': duration,
        'manager_exit_code': manager_code,
        'manager_last_line': log_tail[0][-300:] if log_tail else '',
        'manager_periods': counts,
        'received': summary['received'],
        'unknown_stamps': summary['unknown_stamps'],
        'answered_fraction': round(min(min(summary['received'].values()), periods) / periods, 4),
        'sample_to_command_ms': summary['latency'],
        'sample_to_answer_ms': summary['answer_latency'],  # every joint's command there
    }


def _p99(res: dict[str, Any]) -> float | None:
    return (res.get('sample_to_command_ms') or {}).get('p99_ms')


def _mean(values: list[Any]) -> float | None:
    vals = [v for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


def _ratio(p99s: list[Any], pp99: float | None) -> float | None:
    m = _mean(p99s)
    return round(m / pp99, 3) if m and pp99 else None


def run(quick: bool, domain_id: int | None = None, rounds: int = 2) -> dict[str, Any]:
    """Ping-pong; per mode, bridge and manager runs interleaved in rounds; ping-pong; ratios.

    Round r runs the modes per joint then combined (r even) or the other way round (r odd),
    so that neither mode always runs on the fresher machine.
    """
    duration = 3.0 if quick else 20.0
    n = 1000 if quick else 3000
    rounds = 1 if quick else max(1, rounds)
    log('topic_bridge: ping-pong (before)')
    before = pingpong(n)
    bridge: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    mgr: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    for r in range(rounds):
        order = list(MODES) if r % 2 == 0 else list(MODES)[::-1]
        for label in order:
            log(
                f'topic_bridge: round {r + 1}/{rounds}, {label}: bridge here, real time, '
                f'{duration} s'
            )
            bridge[label].append(bridge_run('realtime', duration, MODES[label]))
        for label in order:
            log(
                f'topic_bridge: round {r + 1}/{rounds}, {label}: controller manager + '
                f'TopicBridge, real time, {duration} s'
            )
            mgr[label].append(manager_run(duration, MODES[label]))
    log('topic_bridge: per joint without SCHED_FIFO and CPU pinning')
    mgr_plain = manager_run(duration, **{'realtime.priority': 0, 'realtime.pin_cpu': False})
    log('topic_bridge: ping-pong (after)')
    after = pingpong(n)
    log('topic_bridge: lockstep')
    lock = {m: bridge_run('lockstep', 2.0 if quick else 5.0, c) for m, c in MODES.items()}
    pp99 = _mean([p.get('p99_ms') for p in (before, after)])
    ratios = {m: _ratio([_p99(x) for x in mgr[m]], pp99) for m in MODES}
    known = {m: v for m, v in ratios.items() if v is not None}
    best = min(known, key=known.__getitem__) if known else None
    return {
        'pingpong_before': before,
        'pingpong_after': after,
        'rounds': rounds,
        'realtime': bridge['per_joint'][0],
        'realtime_combined': bridge['combined'][0],
        'realtime_rounds': bridge,
        'manager_realtime': mgr['per_joint'][0],
        'manager_realtime_combined': mgr['combined'][0],
        'manager_realtime_rounds': mgr,
        'manager_realtime_no_fifo': mgr_plain,
        'lockstep': lock['per_joint'],
        'lockstep_combined': lock['combined'],
        'ratio_p99_manager_over_pingpong_mean': ratios['per_joint'],
        'ratio_p99_manager_combined_over_pingpong_mean': ratios['combined'],
        'ratio_p99_manager_best_over_pingpong_mean': known.get(best) if best else None,
        'best_mode': best,
        'answered_fraction_best_mode': (
            min(x['answered_fraction'] for x in mgr[best]) if best else None
        ),
        # p99 of the last joint's command of each complete answer (per joint: the n-th)
        'ratio_p99_answer_manager_over_pingpong_mean': {
            m: _ratio([(x.get('sample_to_answer_ms') or {}).get('p99_ms') for x in mgr[m]], pp99)
            for m in MODES
        },
        'ratio_p99_bridge_over_pingpong_mean': _ratio(
            [_p99(x) for x in bridge['per_joint']], pp99
        ),
        'ratio_p99_bridge_combined_over_pingpong_mean': _ratio(
            [_p99(x) for x in bridge['combined']], pp99
        ),
        'target': 'p99 sample->command <= 1.5x the inter-process ping-pong p99; '
        '>= 99 % of samples answered (judged on the better command mode)',
        'companion_priority': COMPANION_PRIORITY,
        'load_average_at_end': list(os.getloadavg()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m bench.topic_bridge_bench', description=__doc__)
    ap.add_argument('--quick', action='store_true', help='3 s instead of 20 s')
    ap.add_argument(
        '--no-fifo',
        action='store_true',
        help='driver, trajectory node and '
        'ping-pong at normal priority (default: SCHED_FIFO 30, off the last CPU)',
    )
    ap.add_argument(
        '--rounds',
        type=int,
        default=2,
        help='interleaved rounds of the two command modes (default 2; --quick: 1)',
    )
    args = ap.parse_args(argv)
    global COMPANION_PRIORITY
    if args.no_fifo:
        COMPANION_PRIORITY = 0
    return print_on_a_domain(lambda did: run(args.quick, did, args.rounds))


if __name__ == '__main__':
    sys.exit(main())
