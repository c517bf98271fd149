"""``python -m bench [--quick] [--only NAME[,NAME]]``: fjr performance figures as one JSON
document on stdout (progress on stderr). See bench/README.md."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time
import traceback
from typing import Any, Callable

from bench.common import LoadMonitor, bench_domain, log, set_ros_env, system_info

SECTIONS = (
    'dynamics',
    'offline',
    'studies',
    'startup',
    'graph_lockstep',
    'graph_realtime',
    'realtime',
    'latency_budget',
    'manager',
    'topic_bridge',
    'rt_load',
)

#: Project targets (stated by the project lead) and how each is judged: bench/targets.json.
TARGETS: dict[str, dict[str, Any]] = json.loads(
    Path(__file__).with_name('targets.json').read_text()
)


def _worst(doc: dict[str, Any], mode: str, key: str) -> Any:
    joints = _get(doc, 'realtime', 'realtime', mode, 'per_joint') or {}
    vals = [j.get(key) for j in joints.values() if j.get(key) is not None]
    return max(vals) if vals else None


def _get(doc: dict[str, Any], *path: Any) -> Any:
    cur: Any = doc
    for p in path:
        if isinstance(cur, dict):
            cur = cur.get(p)
        elif isinstance(cur, list) and isinstance(p, int) and -len(cur) <= p < len(cur):
            cur = cur[p]
        else:
            return None
        if cur is None:
            return None
    return cur


def evaluate_targets(doc: dict[str, Any]) -> dict[str, Any]:
    """Each target with its measured value and met / not met / not measured."""
    out = {}

    def judge(name: str, value: Any, upper: bool, extra: dict[str, Any] | None = None) -> None:
        t = dict(TARGETS[name])
        t['measured'] = value
        if value is None:
            t['met'] = None
        else:
            t['met'] = bool(value <= t['limit']) if upper else bool(value >= t['limit'])
        if extra:
            t.update(extra)
        out[name] = t

    judge(
        'startup_help',
        _get(doc, 'startup', 'slowest_help_s'),
        True,
        {'slowest_help_cpu_s': _get(doc, 'startup', 'cpu_s', 'slowest_help')},
    )
    judge(
        'startup_simulate_overhead',
        _get(doc, 'startup', 'overhead_s'),
        True,
        {
            'loop': _get(doc, 'startup', 'loop'),
            'overhead_on_the_jit_s': _get(doc, 'startup', 'overhead_jit_s'),
            'overhead_cpu_s': _get(doc, 'startup', 'cpu_s', 'overhead'),
            'overhead_on_the_jit_cpu_s': _get(doc, 'startup', 'cpu_s', 'overhead_jit'),
        },
    )
    judge('startup_first_after_install', _get(doc, 'startup', 'first_after_warm_ratio'), True)
    judge(
        'dynamics_vs_pinocchio',
        _get(doc, 'dynamics', 'headline_3_joints', 'ratio_fjr_njit_over_pin_cpp'),
        True,
        {
            'python_level_ratio_fjr_kernel_over_pin_aba': _get(
                doc, 'dynamics', 'headline_3_joints', 'ratio_fjr_kernel_py_over_pin_py'
            ),
            'python_level_ratio_fjr_wrapper_over_pin_aba': _get(
                doc, 'dynamics', 'headline_3_joints', 'ratio_fjr_wrapper_py_over_pin_py'
            ),
        },
    )
    runs = _get(doc, 'offline', 'runs') or []
    r20 = [r for r in runs if r.get('sim_s') == 20.0]
    if r20:
        judge(
            'offline_sim1_20s',
            r20[0]['loop_wall_s'],
            True,
            {'total_wall_s_incl_metrics': r20[0]['total_wall_s']},
        )
    else:
        judge(
            'offline_sim1_20s',
            _get(doc, 'offline', 'projected_20_s_loop_wall_s'),
            True,
            {'projected': True},
        )
    judge(
        'simulate_sim1_whole_bag',
        _get(doc, 'studies', 'simulate', 'whole_command_bag_warm_s'),
        True,
        {'cold_s': _get(doc, 'studies', 'simulate', 'whole_command_bag_cold_s')},
    )
    judge(
        'simulate_sim1_whole_no_bag',
        _get(doc, 'studies', 'simulate', 'whole_command_no_bag_warm_s'),
        True,
        {'cold_s': _get(doc, 'studies', 'simulate', 'whole_command_no_bag_cold_s')},
    )
    judge(
        'sweep64_local',
        _get(doc, 'studies', 'sweep', 'local_whole_command_s'),
        True,
        {
            'dask_whole_command_s': _get(doc, 'studies', 'sweep', 'dask_whole_command_s'),
            'dask_results_identical_to_local': _get(
                doc, 'studies', 'sweep', 'dask_results_identical_to_local'
            ),
        },
    )
    for sec, name, key in (
        ('separate', 'lockstep_separate_rtf', 'rtf_stepping'),
        ('composed', 'lockstep_composed_rtf', 'rtf_stepping'),
    ):
        judge(
            name,
            _get(doc, 'graph_lockstep', sec, key),
            False,
            {'rtf_total': _get(doc, 'graph_lockstep', sec, 'rtf_total')},
        )
    judge(
        'realtime_missed_steps',
        _get(doc, 'graph_realtime', 'separate', 'missed_fraction'),
        True,
        {'missed_steps': _get(doc, 'graph_realtime', 'separate', 'missed_steps')},
    )
    judge(
        'realtime_latency_p99',
        _get(doc, 'graph_realtime', 'separate', 'latency_ms', 'p99_ms_median_of_windows'),
        True,
        {
            'p99_ms_worst_window': _get(
                doc, 'graph_realtime', 'separate', 'latency_ms', 'p99_ms_worst_window'
            )
        },
    )
    for mode in ('composed', 'separate'):
        judge(
            f'rt_{mode}_served', _get(doc, 'realtime', 'realtime', mode, 'served_fraction'), False
        )
        judge(
            f'rt_{mode}_latency_p99',
            _get(doc, 'realtime', 'realtime', mode, 'latency_p99_ms'),
            True,
        )
        judge(f'rt_{mode}_error_ratio', _worst(doc, mode, 'max_abs_error_ratio_to_lockstep'), True)
        judge(f'rt_{mode}_chatter', _worst(doc, mode, 'chattering_steps_per_s'), True)
        judge(
            f'lockstep10_{mode}_wall',
            _get(doc, 'realtime', 'lockstep', mode, 'whole_command_wall_s'),
            True,
            {
                'bit_identical': _get(
                    doc, 'realtime', 'lockstep', mode, 'bit_identical_to_simulate'
                )
            },
        )
    for hw, prefix in (('simplant', 'manager_rt'), ('udp_board', 'manager_udp')):
        rt = _get(doc, 'manager', 'realtime', hw) or {}
        joints = (rt.get('per_joint') or {}).values()
        if f'{prefix}_served' in TARGETS:
            judge(f'{prefix}_served', rt.get('served_fraction'), False)
        if f'{prefix}_latency_p99' in TARGETS:
            judge(f'{prefix}_latency_p99', rt.get('latency_p99_ms'), True)
        for key, name in (
            ('max_abs_error_ratio_to_lockstep', 'error_ratio'),
            ('chattering_steps_per_s', 'chatter'),
        ):
            judge(f'{prefix}_{name}', max((j[key] for j in joints), default=None), True)
    judge(
        'manager_lockstep_ratio',
        _get(doc, 'manager', 'lockstep', 'ratio_manager_over_simulate'),
        True,
        {
            'bit_identical': _get(
                doc, 'manager', 'lockstep', 'manager', 'bit_identical_to_simulate'
            ),
            'cpu_ratio': _get(doc, 'manager', 'lockstep', 'cpu_ratio_manager_over_simulate'),
        },
    )
    tb = _get(doc, 'topic_bridge') or {}
    judge(
        'topic_bridge_latency_ratio',
        tb.get('ratio_p99_manager_best_over_pingpong_mean'),
        True,
        {
            'best_mode': tb.get('best_mode'),
            'ratio_per_joint': tb.get('ratio_p99_manager_over_pingpong_mean'),
            'ratio_combined': tb.get('ratio_p99_manager_combined_over_pingpong_mean'),
        },
    )
    judge(
        'topic_bridge_answered',
        tb.get('answered_fraction_best_mode'),
        False,
        {'per_joint': _get(tb, 'manager_realtime', 'answered_fraction')},
    )
    judge(
        'six_processes_lockstep_ratio',
        _get(doc, 'manager', 'lockstep', 'ratio_six_processes_over_simulate'),
        True,
        {'cpu_ratio': _get(doc, 'manager', 'lockstep', 'cpu_ratio_six_processes_over_simulate')},
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m bench', description=__doc__)
    ap.add_argument('--quick', action='store_true', help='short runs (smoke test, ~2 min)')
    ap.add_argument('--only', default='', help=f'comma-separated subset of {",".join(SECTIONS)}')
    args = ap.parse_args(argv)
    only = [s.strip() for s in args.only.split(',') if s.strip()] or list(SECTIONS)
    bad = [s for s in only if s not in SECTIONS]
    if bad:
        ap.error(f'unknown section(s) {bad}; choose from {SECTIONS}')
    set_ros_env(70)  # before anything can import rclpy; the graph runs take their own lock
    t0 = time.monotonic()
    doc: dict[str, Any] = {
        'benchmark': 'fjr',
        'mode': 'quick' if args.quick else 'full',
        'started': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
        'system': system_info(),
        'sections_run': only,
    }
    runners: dict[str, Callable[[], dict[str, Any]]] = {}
    from bench import dynamics, graph_bench, offline

    runners['dynamics'] = lambda: dynamics.run(args.quick)
    runners['offline'] = lambda: offline.run(args.quick)
    from bench import studies_bench

    runners['studies'] = lambda: studies_bench.run(args.quick)
    from bench import startup

    runners['startup'] = lambda: startup.run(args.quick)

    def graph(fn: Callable[[bool, int], dict[str, Any]]) -> Callable[[], dict[str, Any]]:
        def go() -> dict[str, Any]:
            with bench_domain() as did:
                res = fn(args.quick, did)
                res['ros_domain_id'] = did
                return res

        return go

    runners['graph_lockstep'] = graph(graph_bench.run_lockstep)
    runners['graph_realtime'] = graph(graph_bench.run_realtime)
    from bench import realtime_bench

    runners['realtime'] = graph(realtime_bench.run_realtime)
    runners['latency_budget'] = lambda: realtime_bench.run_latency_budget(args.quick)
    from bench import manager_bench

    runners['manager'] = graph(manager_bench.run)
    from bench import topic_bridge_bench

    runners['topic_bridge'] = graph(topic_bridge_bench.run)
    from bench import rt_load

    runners['rt_load'] = graph(rt_load.run)
    for name in only:
        log(f'=== {name}')
        mon = LoadMonitor().start()
        ts = time.monotonic()
        try:
            doc[name] = runners[name]()
        except Exception as exc:  # noqa: BLE001 - one failed section must not hide the rest
            doc[name] = {
                'error': f'{type(exc).__name__}: {exc}',
                'traceback': traceback.format_exc()[-3000:],
            }
        doc[name]['section_wall_s'] = round(time.monotonic() - ts, 2)
        doc[name]['machine_load_during_section'] = mon.stop()
    doc['targets'] = evaluate_targets(doc)
    doc['total_wall_s'] = round(time.monotonic() - t0, 1)
    doc['system']['loadavg_at_end'] = list(__import__('os').getloadavg())
    json.dump(doc, sys.stdout, indent=2)
    sys.stdout.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
