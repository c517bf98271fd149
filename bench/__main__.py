"""``python -m bench [--quick] [--only NAME[,NAME]]``: fjr performance figures as one JSON
document on stdout (progress on stderr). See bench/README.md."""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from typing import Any, Callable

from bench.common import bench_domain, LoadMonitor, log, set_ros_env, system_info

SECTIONS = ('dynamics', 'offline', 'studies', 'graph_lockstep', 'graph_realtime', 'realtime',
            'latency_budget')

#: Project targets (stated by the project lead) and how each is judged here.
TARGETS: dict[str, dict[str, Any]] = {
    'dynamics_vs_pinocchio': {
        'target': 'fjr forward dynamics <= 2x pinocchio aba',
        'judged_on': 'dynamics.headline_3_joints.ratio_fjr_njit_over_pin_cpp (both without '
                     'Python call overhead); the Python-level ratio is reported alongside',
        'limit': 2.0},
    'offline_sim1_20s': {
        'target': 'offline sim1 20 s in <= 1 s wall',
        'judged_on': 'offline.runs[sim_s=20].loop_wall_s (--quick: projected from 1 s)',
        'limit': 1.0},
    'simulate_sim1_whole_bag': {
        'target': 'fjr simulate sim1 (20 s, bag and metrics) <= 1.0 s whole command, warm',
        'judged_on': 'studies.simulate.whole_command_bag_warm_s (cold run shown too)',
        'limit': 1.0},
    'simulate_sim1_whole_no_bag': {
        'target': 'fjr simulate sim1 --no-bag <= 0.6 s whole command, warm',
        'judged_on': 'studies.simulate.whole_command_no_bag_warm_s', 'limit': 0.6},
    'sweep64_local': {
        'target': 'fjr sweep sim1 --duration 5, 64-run grid, --no-bag: <= 15 s wall',
        'judged_on': 'studies.sweep.local_whole_command_s (Dask run and identity shown too)',
        'limit': 15.0},
    'lockstep_separate_rtf': {
        'target': 'lockstep graph, separate processes, RTF >= 1.0',
        'judged_on': 'graph_lockstep.separate.rtf_stepping (rtf_total shown too)',
        'limit': 1.0},
    'lockstep_composed_rtf': {
        'target': 'lockstep graph, composed, RTF >= 2.0',
        'judged_on': 'graph_lockstep.composed.rtf_stepping (rtf_total shown too)',
        'limit': 2.0},
    'realtime_missed_steps': {
        'target': 'real-time graph: <= 0.1 % missed steps',
        'judged_on': 'graph_realtime.separate.missed_fraction', 'limit': 0.001},
    'realtime_latency_p99': {
        'target': 'real-time graph: step latency p99 <= 0.5 ms',
        'judged_on': 'graph_realtime.separate.latency_ms.p99_ms_median_of_windows '
                     '(worst window shown too)', 'limit': 0.5},
    'rt_composed_served': {
        'target': 'real time, composed, 20 s: >= 99.5 % of periods served',
        'judged_on': 'realtime.realtime.composed.served_fraction', 'limit': 0.995},
    'rt_composed_latency_p99': {
        'target': 'real time, composed: p99 sample->command latency <= 0.4 ms',
        'judged_on': 'realtime.realtime.composed.latency_p99_ms', 'limit': 0.4},
    'rt_composed_error_ratio': {
        'target': 'real time, composed: per-joint max |e| <= 1.05x lockstep',
        'judged_on': 'worst joint of realtime.realtime.composed.per_joint.'
                     'max_abs_error_ratio_to_lockstep', 'limit': 1.05},
    'rt_composed_chatter': {
        'target': 'real time, composed: chatter <= 1 jump/s',
        'judged_on': 'worst joint chattering_steps_per_s', 'limit': 1.0},
    'rt_separate_served': {
        'target': 'real time, six processes: >= 95 % of periods served',
        'judged_on': 'realtime.realtime.separate.served_fraction', 'limit': 0.95},
    'rt_separate_latency_p99': {
        'target': 'real time, six processes: p99 latency <= 2 ms',
        'judged_on': 'realtime.realtime.separate.latency_p99_ms', 'limit': 2.0},
    'rt_separate_error_ratio': {
        'target': 'real time, six processes: per-joint max |e| <= 1.25x lockstep',
        'judged_on': 'worst joint max_abs_error_ratio_to_lockstep', 'limit': 1.25},
    'rt_separate_chatter': {
        'target': 'real time, six processes: chatter <= 5 jumps/s',
        'judged_on': 'worst joint chattering_steps_per_s', 'limit': 5.0},
    'lockstep10_composed_wall': {
        'target': 'lockstep 10 s, composed, whole command <= 5 s wall (bit-identical)',
        'judged_on': 'realtime.lockstep.composed.whole_command_wall_s', 'limit': 5.0},
    'lockstep10_separate_wall': {
        'target': 'lockstep 10 s, six processes, whole command <= 12 s wall (bit-identical)',
        'judged_on': 'realtime.lockstep.separate.whole_command_wall_s', 'limit': 12.0},
}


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

    judge('dynamics_vs_pinocchio',
          _get(doc, 'dynamics', 'headline_3_joints', 'ratio_fjr_njit_over_pin_cpp'), True,
          {'python_level_ratio_fjr_kernel_over_pin_aba':
           _get(doc, 'dynamics', 'headline_3_joints', 'ratio_fjr_kernel_py_over_pin_py'),
           'python_level_ratio_fjr_wrapper_over_pin_aba':
           _get(doc, 'dynamics', 'headline_3_joints', 'ratio_fjr_wrapper_py_over_pin_py')})
    runs = _get(doc, 'offline', 'runs') or []
    r20 = [r for r in runs if r.get('sim_s') == 20.0]
    if r20:
        judge('offline_sim1_20s', r20[0]['loop_wall_s'], True,
              {'total_wall_s_incl_metrics': r20[0]['total_wall_s']})
    else:
        judge('offline_sim1_20s', _get(doc, 'offline', 'projected_20_s_loop_wall_s'), True,
              {'projected': True})
    judge('simulate_sim1_whole_bag',
          _get(doc, 'studies', 'simulate', 'whole_command_bag_warm_s'), True,
          {'cold_s': _get(doc, 'studies', 'simulate', 'whole_command_bag_cold_s')})
    judge('simulate_sim1_whole_no_bag',
          _get(doc, 'studies', 'simulate', 'whole_command_no_bag_warm_s'), True,
          {'cold_s': _get(doc, 'studies', 'simulate', 'whole_command_no_bag_cold_s')})
    judge('sweep64_local', _get(doc, 'studies', 'sweep', 'local_whole_command_s'), True,
          {'dask_whole_command_s': _get(doc, 'studies', 'sweep', 'dask_whole_command_s'),
           'dask_results_identical_to_local':
           _get(doc, 'studies', 'sweep', 'dask_results_identical_to_local')})
    for sec, name, key in (('separate', 'lockstep_separate_rtf', 'rtf_stepping'),
                           ('composed', 'lockstep_composed_rtf', 'rtf_stepping')):
        judge(name, _get(doc, 'graph_lockstep', sec, key), False,
              {'rtf_total': _get(doc, 'graph_lockstep', sec, 'rtf_total')})
    judge('realtime_missed_steps', _get(doc, 'graph_realtime', 'separate', 'missed_fraction'),
          True, {'missed_steps': _get(doc, 'graph_realtime', 'separate', 'missed_steps')})
    judge('realtime_latency_p99',
          _get(doc, 'graph_realtime', 'separate', 'latency_ms', 'p99_ms_median_of_windows'),
          True, {'p99_ms_worst_window':
                 _get(doc, 'graph_realtime', 'separate', 'latency_ms', 'p99_ms_worst_window')})
    for mode in ('composed', 'separate'):
        judge(f'rt_{mode}_served', _get(doc, 'realtime', 'realtime', mode, 'served_fraction'),
              False)
        judge(f'rt_{mode}_latency_p99',
              _get(doc, 'realtime', 'realtime', mode, 'latency_p99_ms'), True)
        judge(f'rt_{mode}_error_ratio', _worst(doc, mode, 'max_abs_error_ratio_to_lockstep'),
              True)
        judge(f'rt_{mode}_chatter', _worst(doc, mode, 'chattering_steps_per_s'), True)
        judge(f'lockstep10_{mode}_wall',
              _get(doc, 'realtime', 'lockstep', mode, 'whole_command_wall_s'), True,
              {'bit_identical': _get(doc, 'realtime', 'lockstep', mode,
                                     'bit_identical_to_simulate')})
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
    doc: dict[str, Any] = {'benchmark': 'fjr', 'mode': 'quick' if args.quick else 'full',
                           'started': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
                           'system': system_info(), 'sections_run': only}
    runners: dict[str, Callable[[], dict[str, Any]]] = {}
    from bench import dynamics, graph_bench, offline
    runners['dynamics'] = lambda: dynamics.run(args.quick)
    runners['offline'] = lambda: offline.run(args.quick)
    from bench import studies_bench
    runners['studies'] = lambda: studies_bench.run(args.quick)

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
    for name in only:
        log(f'=== {name}')
        mon = LoadMonitor().start()
        ts = time.monotonic()
        try:
            doc[name] = runners[name]()
        except Exception as exc:  # noqa: BLE001 - one failed section must not hide the rest
            doc[name] = {'error': f'{type(exc).__name__}: {exc}',
                         'traceback': traceback.format_exc()[-3000:]}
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
