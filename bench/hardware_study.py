"""The hardware-law study of docs/hardware_law.md (``make hardware-study``).

``python -m bench.hardware_study latency DIR [--workers N]``: the latency runs (Sim 1, 20 s,
the offline latency emulator) of the paper's law (ideal sensors), the hardware law
(``sim1_hardware``: realistic sensors) and the composite baseline (realistic sensors), into
``DIR/latency.json``.

``python -m bench.hardware_study gaps DIR [--workers N]``: the hardware law on the offline
latency emulator with jittered latency and dropped samples (irregular sample intervals, the
real-time loop's gaps), with and without ``hw.gap_aware`` and ``hw.tde_filter_s``, against
its lockstep run, into ``DIR/gaps.json``.

``python -m bench.hardware_study stalls DIR [--workers N]``: the hardware law on the offline
latency emulator with stalls (a step's commands all 1–12 ms late: a real-time loop
descheduled between read and write, ``LatencyModel.stall``), with ``hw.received_voltage``
held (as shipped), paper (the law's own v_{k−1}) and mean, into ``DIR/stalls.json``.

``python -m bench.hardware_study realtime DIR [--duration S]``: the same variants on the
real-time node graphs (``fjr run sim1_hardware --realtime``, six processes, ``--composed``,
and ``--composed --hardware fjr/TopicBridge``: fjr's plant node as the driver in a process
of its own; ``--graphs`` picks), one after the other, into ``DIR/realtime.json`` (wall-clock
figures: they depend on the machine's load, stated with them). ``--driver-priorities P …``:
the driver-process graph once per SCHED_FIFO priority of its driver, alternating with the
others; ``--recorder-scheduling fifo nice``: the composed and driver graphs once with the
recorder at SCHED_FIFO, once at normal scheduling (docs/manager.md, "Real-time
priorities"); each row has the steal per CPU and the
sample stamps' gaps.

``python -m bench.hardware_study report DIR``: the Markdown tables (stdout) and the figures
``docs/img/hardware_{sensors,latency,stability}.png`` from what ``make hardware-study`` wrote
into DIR (``sensors-<law>/results.csv``, ``latency.json``, ``stability-<law>/results.csv``).
Every number printed is one of those measured values.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
import contextlib
import itertools
import json
import math
from pathlib import Path
import sys
import tempfile
from typing import Any

import numpy as np

from fjr_report.study_report import joints_of, worst
from fjr_rt.thresholds import THRESHOLDS_OFF as NO_THRESHOLDS
from fjr_study.sweep import read_results

#: law -> (scenario, --set overrides): the three laws of the study.
REALISTIC = (
    'sensor.encoder_counts_per_rev=16384',
    'sensor.noise_rad=1e-4',
    'sensor.velocity=difference',
)
LAWS: dict[str, tuple[str, tuple[str, ...]]] = {
    'paper': ('sim1', ()),
    'hardware': ('sim1_hardware', ()),
    'composite': ('sim1', ('controller=composite', *REALISTIC)),
}
LABELS = {'paper': "paper's law", 'hardware': 'hardware law', 'composite': 'composite'}
#: (latency, jitter) [ms] of the latency study.
LATENCIES = [
    (0.0, 0.0),
    (0.2, 0.0),
    (0.4, 0.0),
    (0.6, 0.0),
    (0.8, 0.0),
    (1.0, 0.0),
    (0.2, 0.6),
    (0.5, 0.5),
    (0.0, 1.0),
    (1.5, 0.0),
    (2.0, 0.0),
    (3.0, 0.0),
    (1.0, 2.0),
    (0.2, 2.8),
]
CHATTER_FREE = 1.0
IMG = Path(__file__).resolve().parents[1] / 'docs' / 'img'


def _latency_run(job: tuple[str, float, float]) -> dict[str, Any]:
    from fjr_sim.latency import LatencyModel
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    law, lat, jit = job
    sid, sets = LAWS[law]
    model = LatencyModel(latency_s=lat / 1e3, jitter_s=jit / 1e3) if lat or jit else None
    with tempfile.TemporaryDirectory() as tmp:
        m = simulate(load_scenario(sid, sets), Path(tmp), latency=model, bag=False).metrics
    js = m['joints'].values()
    return {
        'law': law,
        'latency_ms': lat,
        'jitter_ms': jit,
        'max_abs_error_rad': max(j['max_abs_error_rad'] for j in js),
        'chattering_steps_per_s': max(j['chattering_steps_per_s'] for j in js),
        'saturated_fraction': max(j['saturated_fraction'] for j in js),
    }


def latency(out: Path, workers: int, laws: list[str] | None = None) -> None:
    """Run the latency study into ``out/latency.json``: every law, or ``laws`` (their rows
    replace those already in the file, the others' are kept)."""
    laws = list(LAWS) if laws is None else laws
    jobs = [(law, lat, jit) for law in laws for lat, jit in LATENCIES]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_latency_run, jobs))
    out.mkdir(parents=True, exist_ok=True)
    path = out / 'latency.json'
    old = json.loads(path.read_text()) if path.exists() else []
    kept = [r for r in old if r['law'] not in laws]
    path.write_text(json.dumps(kept + rows, indent=2))


#: The hardware law's variants of the gap studies: name -> --set overrides of sim1_hardware.
VARIANTS: dict[str, tuple[str, ...]] = {
    'as shipped': (),
    'no gap-aware steps': ('hw.gap_aware=false',),
    'no TDE filter': ('hw.tde_filter_s=0',),
    'no gap-aware steps, no TDE filter': ('hw.gap_aware=false', 'hw.tde_filter_s=0'),
}
#: (latency, jitter [ms], drop probability, seed) of the gap study: uniform latency of
#: p99 ≈ 1.0 and ≈ 1.8 ms, and 1–10 % of the samples dropped (gaps of 2 ε and longer).
GAP_CASES = [(0.2, 0.0, 0.01, 0), (0.2, 0.8, 0.05, 0), (0.2, 1.6, 0.02, 1), (0.5, 1.0, 0.1, 2)]
GAP_S = 10.0


def _worst(metrics: dict[str, Any]) -> dict[str, float]:
    js = metrics['joints']
    return {
        k: max(j[k] for j in js.values())
        for k in ('max_abs_error_rad', 'chattering_steps_per_s', 'saturated_fraction')
    }


def _gap_run(job: tuple[str, tuple[float, float, float, int] | None]) -> dict[str, Any]:
    from fjr_sim.latency import LatencyModel
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    name, case = job
    model = (
        None
        if case is None
        else LatencyModel(
            latency_s=case[0] / 1e3, jitter_s=case[1] / 1e3, drop=case[2], seed=case[3]
        )
    )
    with tempfile.TemporaryDirectory() as tmp:
        m = simulate(
            load_scenario('sim1_hardware', VARIANTS[name]),
            Path(tmp),
            GAP_S,
            latency=model,
            bag=False,
        ).metrics
    per = {
        j: {k: v[k] for k in ('max_abs_error_rad', 'chattering_steps_per_s')}
        for j, v in m['joints'].items()
    }
    return {'variant': name, 'case': case, **_worst(m), 'joints': per}


def gaps(out: Path, workers: int) -> None:
    """The gap study into ``out/gaps.json`` (each variant's lockstep run is its reference)."""
    jobs = [(name, case) for name in VARIANTS for case in [None, *GAP_CASES]]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_gap_run, jobs))
    out.mkdir(parents=True, exist_ok=True)
    (out / 'gaps.json').write_text(json.dumps(rows, indent=2))


#: The received-voltage variants of the stall study: name -> --set overrides of sim1_hardware.
STALL_VARIANTS: dict[str, tuple[str, ...]] = {
    'held (as shipped)': (),
    'paper: v_{k-1}': ('hw.received_voltage=paper',),
    'mean': ('hw.received_voltage=mean',),
}
#: (latency, jitter [ms], stall probability per step, seed): latency uniform in 0.2–0.5 ms
#: and 1 % or 5 % of the steps stalled by 1–12 ms (the ad-hoc emulation of the six-process
#: graph's late commands, docs/hardware_law.md); and a latency beyond one period, no stall.
STALL_CASES = [(0.2, 0.3, 0.01, 0), (0.2, 0.3, 0.05, 1), (0.5, 1.0, 0.0, 0)]
STALL_S = 10.0


def _stall_run(job: tuple[str, tuple[float, float, float, int]]) -> dict[str, Any]:
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import LatencyModel, simulate

    name, case = job
    model = LatencyModel(
        latency_s=case[0] / 1e3, jitter_s=case[1] / 1e3, stall=case[2], seed=case[3]
    )
    with tempfile.TemporaryDirectory() as tmp:
        m = simulate(
            load_scenario('sim1_hardware', STALL_VARIANTS[name]),
            Path(tmp),
            STALL_S,
            latency=model,
            bag=False,
        ).metrics
    return {'variant': name, 'case': case, **_worst(m)}


def stalls(out: Path, workers: int) -> None:
    """The stall study into ``out/stalls.json``."""
    jobs = [(name, case) for name in STALL_VARIANTS for case in STALL_CASES]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_stall_run, jobs))
    out.mkdir(parents=True, exist_ok=True)
    (out / 'stalls.json').write_text(json.dumps(rows, indent=2))


def held_samples(v: np.ndarray) -> np.ndarray:
    """Which samples' voltage is bit-identical to the previous one's: not answered (held).

    Parameters
    ----------
    v : ndarray, shape (N,)
        One motor's voltage in force at each sample [V].
    """
    return np.concatenate([[False], v[1:] == v[:-1]])


def _gap_figures(run: Any, after_s: float = 0.05) -> dict[str, Any]:
    """Per joint: samples held, gaps (runs of held samples, or sample stamps more than 1.5
    periods apart: samples the loop never took), and jumps > 2 V within ``after_s`` after
    a gap's end (chatter window t >= 1 s)."""
    from fjr_msgs_py.chatter import CHATTER_FROM_S, CHATTER_JUMP_V

    t = run.t_cmd - run.t[0]
    eps = float(np.median(np.diff(run.t)))
    skipped = t[1:][np.diff(t) > 1.5 * eps]  # the loop was late: samples not taken
    out = {}
    for j, name in enumerate(run.joint_names):
        v = run.voltage[:, j]
        held = held_samples(v)
        ends = np.union1d(t[1:][held[:-1] & ~held[1:]], skipped)  # first sample after a gap
        jump = np.concatenate([[False], np.abs(np.diff(v)) > CHATTER_JUMP_V])
        jt = t[jump & (t >= CHATTER_FROM_S)]
        near = sum(1 for x in jt if np.any((x >= ends) & (x - ends <= after_s)))
        out[name] = {
            'held_samples': int(held.sum()),
            'gaps': int(ends.size),
            'jumps': int(jt.size),
            'jumps_within_50ms_after_a_gap': int(near),
        }
    return out


def _sample_gaps(t: np.ndarray, over_s: float = 0.005) -> list[list[float]]:
    """The sample stamps' gaps longer than ``over_s``: [start since the first sample [s],
    length [ms]] each (the driver stalled; RT throttling stops a CPU's real-time threads for
    up to 50 ms once a second, so its gaps recur about 1 s apart)."""
    d = np.diff(t)
    at = np.flatnonzero(d > over_s)
    return [[round(float(t[i] - t[0]), 4), round(1e3 * float(d[i]), 2)] for i in at]


def _stalled_samples(
    bag: Path, eps: float, span_ns: tuple[int, int] | None = None
) -> dict[str, int] | None:
    """Per joint: recorded samples whose applied-voltage record (``<joint>_applied``) says no
    command took effect for more than 2.5 periods, where ``held`` acts
    (:data:`fjr_hardware.received.STALL_INTERVALS`, judged on one period between samples),
    stamped within ``span_ns`` (first, last) if given; None when the samples carry no
    record."""
    from rosbags.highlevel import AnyReader

    from fjr_hardware.received import STALL_INTERVALS
    from fjr_msgs_py.cdr import decode_joint_state
    from fjr_msgs_py.contract import APPLIED_SUFFIX, JOINT_STATES

    out: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        cons = [c for c in reader.connections if c.topic == JOINT_STATES]
        for _, _, data in reader.messages(connections=cons):
            stamp, names, _, _, eff = decode_joint_state(data)
            if span_ns is not None and not span_ns[0] <= stamp <= span_ns[1]:
                continue
            for name, age in zip(names, eff):
                if name.endswith(APPLIED_SUFFIX):
                    joint = name[: -len(APPLIED_SUFFIX)]
                    out[joint] = out.get(joint, 0) + int(age > STALL_INTERVALS * eps)
    return out or None


def _rnd(x: float, digits: int = 4) -> float | None:
    """``bench.common.rnd``, None for a non-finite value (a figure the run did not give)."""
    from bench.common import rnd

    return rnd(x, digits) if math.isfinite(x) else None


def realtime(
    out: Path,
    duration: float,
    graphs: tuple[str, ...] = ('six processes', 'composed'),
    variants: tuple[str, ...] = ('as shipped', 'no gap-aware steps, no TDE filter'),
    repeats: int = 1,
    driver_priorities: tuple[int | None, ...] = (None,),
    recorder_scheduling: tuple[str | None, ...] = (None,),
) -> None:
    """The real-time graphs, each variant (of VARIANTS or STALL_VARIANTS), into
    ``out/realtime.json`` (module docstring); ``repeats`` rounds of every (variant, graph),
    the variants alternating within a round (side by side: the same machine state), each
    row with the machine's load and the hypervisor's steal over its run (all CPUs and per
    CPU). ``driver_priorities``: the driver-process graph once per SCHED_FIFO priority of
    its driver (None: as shipped, :data:`fjr_rt.process.COMPANION_OFFSET`), alternating
    within the round too; ``recorder_scheduling`` likewise, for the composed and driver
    graphs: ``fifo`` (SCHED_FIFO, :data:`~fjr_rt.process.COMPANION_OFFSET`) or ``nice``
    (normal scheduling at :data:`~fjr_rt.process.RECORDER_NICE`, every CPU); None as shipped."""
    import os

    from bench.common import LoadMonitor, steal_s_per_cpu
    from bench.realtime_bench import _plant_final
    from fjr_bag.bag_read import controlled_span, read_run
    from fjr_bringup.graph import run_graph
    from fjr_msgs_py.errors import FjrError
    from fjr_sim.metrics import run_metrics
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    out.mkdir(parents=True, exist_ok=True)
    path = out / 'realtime.json'
    rows = json.loads(path.read_text()) if path.exists() else []
    table = {**VARIANTS, **STALL_VARIANTS}
    refs = {}
    for name in variants:
        with tempfile.TemporaryDirectory() as tmp:
            refs[name] = _worst(
                simulate(
                    load_scenario('sim1_hardware', table[name]), Path(tmp), duration, bag=False
                ).metrics
            )
    runs = [
        (graph, name, prio, rec)
        for graph in graphs
        for name in variants
        for prio in (driver_priorities if graph == 'driver process' else (None,))
        for rec in (recorder_scheduling if graph != 'six processes' else (None,))
    ]
    for _, (graph, name, prio, rec) in itertools.product(range(repeats), runs):
        ref = refs[name]
        composed = graph in ('composed', 'driver process')
        manager = dict(NO_THRESHOLDS)  # the loop owner, manager or plant, measures only
        if graph == 'driver process':  # fjr's plant node as the TopicBridge's driver
            assert manager is not None
            manager['hardware.plugin'] = 'fjr/TopicBridge'
        load = os.getloadavg()[0]
        monitor = LoadMonitor().start()
        steal0 = steal_s_per_cpu()
        with (
            tempfile.TemporaryDirectory() as tmp,
            _driver_priority(prio),
            _recorder_scheduling(rec),
        ):
            try:
                res = run_graph(
                    load_scenario('sim1_hardware', table[name]),
                    Path(tmp) / 'run',
                    duration,
                    realtime=True,
                    composed=composed,
                    echo_plant=False,
                    manager_params=manager,
                )
                usage = _run_usage(monitor, steal0, graph)  # over the run, not its read-back
            except FjrError as exc:  # e.g. a node that gave up on a stalled machine
                rows.append(
                    {
                        'variant': name,
                        'graph': graph,
                        'duration_s': duration,
                        'load_average_1min_at_start': _rnd(load, 2),
                        **_run_usage(monitor, steal0, graph),
                        'error': str(exc).splitlines()[0][:300],
                        'error_log_tail': str(exc)[-2000:],  # the failed node's last log lines
                        'manager_error': _last_manager_error(Path(tmp) / 'run'),
                    }
                )
                path.write_text(json.dumps(rows, indent=2))
                continue
            run = read_run(res.bag)
            if graph == 'driver process':  # its plant runs before and after the manager
                run = controlled_span(run)[0]
            final = _plant_final(run)
            m = _worst(run_metrics(run))
            rows.append(
                {
                    'variant': name,
                    'graph': graph,
                    'duration_s': duration,
                    'load_average_1min_at_start': _rnd(load, 2),
                    'longest_sample_interval_ms': _rnd(1e3 * float(np.diff(run.t).max()), 2),
                    'sample_gaps': _sample_gaps(run.t),
                    'longest_command_interval_ms': _rnd(1e3 * float(np.diff(run.t_cmd).max()), 2),
                    'load_average_1min_at_end': _rnd(os.getloadavg()[0], 2),
                    **usage,
                    **{k: _rnd(v, 4) for k, v in m.items()},
                    'max_abs_error_ratio_to_lockstep': _rnd(
                        m['max_abs_error_rad'] / ref['max_abs_error_rad'], 4
                    ),
                    'latency_p99_ms': _rnd(float(final.get('latency_p99_ms', 'nan')), 3),
                    'latency_max_ms': _rnd(float(final.get('latency_max_ms', 'nan')), 3),
                    'served_fraction': _rnd(float(final.get('served_fraction', 'nan')), 4),
                    'joints': _gap_figures(run),
                    'stalled_samples': _stalled_samples(
                        res.bag,
                        load_scenario('sim1_hardware').control_period,
                        # the commands' span, half a period wider (float seconds: ~0.2 µs)
                        (round(run.t_cmd[0] * 1e9) - 500_000, round(run.t_cmd[-1] * 1e9) + 500_000)
                        if run.t_cmd.size
                        else None,
                    ),
                }
            )
        path.write_text(json.dumps(rows, indent=2))


@contextlib.contextmanager
def _driver_priority(priority: int | None) -> Iterator[None]:
    """The driver process's SCHED_FIFO ``priority`` for the runs inside (None: as shipped)."""
    from unittest import mock

    from fjr_rt import process

    if priority is None:
        yield
        return
    with mock.patch.dict(process.COMPANION_OFFSET, plant=priority - _other_threads_priority()):
        yield


@contextlib.contextmanager
def _recorder_scheduling(how: str | None) -> Iterator[None]:
    """The recorder at SCHED_FIFO (``fifo``) or a nice value (``nice``) inside (None: as
    shipped)."""
    from unittest import mock

    from fjr_rt import process

    if how is None:
        yield
        return
    nice = {'recorder': process.RECORDER_NICE} if how == 'nice' else {}
    with mock.patch.dict(process.COMPANION_NICE, nice, clear=True):
        yield


def _recorder_scheduling_of(graph: str) -> str | None:
    """How the composed and driver graphs' recorder is scheduled now (None: six processes)."""
    from fjr_rt.process import COMPANION_NICE

    if graph == 'six processes':
        return None
    return f'nice {COMPANION_NICE["recorder"]}' if 'recorder' in COMPANION_NICE else 'fifo'


def _run_usage(monitor: Any, steal0: list[float], graph: str) -> dict[str, Any]:
    """The machine's use over a run (``monitor``, the steal per CPU since ``steal0`` [ms])
    and the driver's SCHED_FIFO priority."""
    from bench.common import steal_s_per_cpu

    return {
        **monitor.stop(),
        'steal_ms_per_cpu': [round(1e3 * (b - a), 1) for a, b in zip(steal0, steal_s_per_cpu())],
        'driver_priority': _driver_priority_of(graph),
        'recorder_scheduling': _recorder_scheduling_of(graph),
    }


def _driver_priority_of(graph: str) -> int | None:
    """The SCHED_FIFO priority the driver-process graph's driver gets now (None: no driver)."""
    from fjr_rt.process import companion_priority

    if graph != 'driver process':
        return None
    return companion_priority('plant', _other_threads_priority())


def _other_threads_priority() -> int:
    """The manager's ``realtime.other_threads_priority`` as shipped."""
    from fjr_manager.node_params_gen import ManagerNodeParams

    return int(str(ManagerNodeParams.spec('realtime.other_threads_priority').default))


def _last_manager_error(run_dir: Path) -> str:
    """The controller manager's last ERROR on /diagnostics in the run's bag ('' if none)."""
    from fjr_bag.bag_read import read_run

    try:
        diags = read_run(run_dir / 'bag').diagnostics
    except Exception:  # noqa: BLE001 - a bag a failed run left unreadable: nothing to say
        return ''
    errors = [d['message'] for d in diags if d['name'] == 'controller_manager' and d['level'] == 2]
    return errors[-1][:400] if errors else ''


def _gap_table(base: Path) -> str:
    rows = json.loads((base / 'gaps.json').read_text())
    ref = {r['variant']: r['max_abs_error_rad'] for r in rows if r['case'] is None}
    lines = [
        '| latency + jitter [ms], drop, seed | '
        + ' | '.join(f'{v}: chatter [1/s] / max \\|e\\| ÷ lockstep' for v in VARIANTS)
        + ' |',
        '|---|' + '---|' * len(VARIANTS),
    ]
    for case in [None, *GAP_CASES]:
        cells = []
        for v in VARIANTS:
            r = next(
                x
                for x in rows
                if x['variant'] == v and (x['case'] == list(case) if case else x['case'] is None)
            )
            cells.append(
                f'{r["chattering_steps_per_s"]:.2f} / {r["max_abs_error_rad"] / ref[v]:.3f}'
            )
        label = (
            'lockstep (no emulator)'
            if case is None
            else f'{case[0]:g} + {case[1]:g}, {100 * case[2]:g} %, {case[3]}'
        )
        lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _pct(x: float | None) -> str:
    return '—' if x is None else f'{100 * x:.1f}'


def _realtime_table(base: Path) -> str:
    rows = json.loads((base / 'realtime.json').read_text())
    lines = [
        '| variant | graph | load (start / end) | steal [%] | served [%] | chatter [1/s] | '
        'max \\|e\\| ÷ lockstep | p99 / max latency [ms] | gaps | jumps after a gap / jumps '
        '(all joints) | stalled samples (all joints) |',
        '|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        if 'error' in r:
            lines.append(
                f'| {r["variant"]} | {r["graph"]} | '
                f'{r["load_average_1min_at_start"]:g} | {_pct(r.get("steal_fraction"))} | '
                f'failed: {r["error"]} | | | | | | |'
            )
            continue
        js = r['joints'].values()
        stalled = sum(r['stalled_samples'].values()) if r.get('stalled_samples') else '—'

        def f(key: str, fmt: str, row: dict[str, Any] = r) -> str:
            return '—' if row.get(key) is None else format(row[key], fmt)

        graph = r['graph'] + (
            f' (driver FIFO {r["driver_priority"]})' if r.get('driver_priority') else ''
        )
        lines.append(
            f'| {r["variant"]} | {graph} | {f("load_average_1min_at_start", "g")} / '
            f'{f("load_average_1min_at_end", "g")} | {_pct(r.get("steal_fraction"))} | '
            f'{_pct(r.get("served_fraction"))} | {f("chattering_steps_per_s", ".1f")} | '
            f'{f("max_abs_error_ratio_to_lockstep", ".3f")} | {f("latency_p99_ms", "g")} / '
            f'{f("latency_max_ms", "g")} | {sum(j["gaps"] for j in js)} | '
            f'{sum(j["jumps_within_50ms_after_a_gap"] for j in js)} / '
            f'{sum(j["jumps"] for j in js)} | {stalled} |'
        )
    return '\n'.join(lines)


def _grid(path: Path, keys: list[str]) -> list[tuple[tuple[Any, ...], float, float, float]]:
    rows = read_results(path)
    js = joints_of(rows)
    return [
        (
            tuple(r[k] for k in keys),
            worst(r, 'max_abs_error_rad', js),
            worst(r, 'chattering_steps_per_s', js),
            worst(r, 'saturated_fraction', js),
        )
        for r in rows
    ]


SENSOR_KEYS = ['sensor.encoder_counts_per_rev', 'sensor.noise_rad', 'sensor.velocity']
STAB_KEYS = ['motor.rotor_inertia_kgm2', 'control_period_s', 'motor.inductance_h']


def _sensor_table(base: Path) -> tuple[str, dict[str, list[Any]]]:
    grids = {
        law: _grid(base / f'sensors-{law}' / 'results.csv', SENSOR_KEYS)
        for law in LAWS
        if (base / f'sensors-{law}' / 'results.csv').exists()
    }
    lines = [
        '| counts/rev | σ [rad] | velocity | '
        + ' | '.join(
            f'{LABELS[law]}: max \\|e\\| [rad] / chatter [1/s] / sat. [%]' for law in grids
        )
        + ' |',
        '|---|---|---|' + '---|' * len(grids),
    ]
    for i, (key, *_rest) in enumerate(next(iter(grids.values()))):
        cells = [f'{g[i][1]:.4f} / {g[i][2]:.1f} / {100 * g[i][3]:.1f}' for g in grids.values()]
        lines.append(f'| {int(key[0])} | {key[1]:g} | {key[2]} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines), grids


def _latency_table(base: Path) -> tuple[str, list[dict[str, Any]]]:
    rows = json.loads((base / 'latency.json').read_text())
    lines = [
        '| latency + jitter [ms] | '
        + ' | '.join(f'{LABELS[law]}: max \\|e\\| [rad] / chatter [1/s]' for law in LAWS)
        + ' |',
        '|---|' + '---|' * len(LAWS),
    ]
    for lat, jit in LATENCIES:
        cells = []
        for law in LAWS:
            r = next(
                x
                for x in rows
                if x['law'] == law and x['latency_ms'] == lat and x['jitter_ms'] == jit
            )
            cells.append(f'{r["max_abs_error_rad"]:.4f} / {r["chattering_steps_per_s"]:.1f}')
        lines.append(f'| {lat:g} + {jit:g} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines), rows


def _stability(base: Path) -> tuple[str, dict[str, Any]]:
    maps = {}
    for name in sorted(p.name.split('-', 1)[1] for p in base.glob('stability-*')):
        maps[name] = _grid(base / f'stability-{name}' / 'results.csv', STAB_KEYS)
    lines = ['| map | chatter-free cells (≤ 1 jump/s) of 72 | ≤ 5 jumps/s |', '|---|---|---|']
    for name, g in maps.items():
        free = sum(1 for _, _, c, _ in g if c <= CHATTER_FREE)
        lines.append(f'| {name} | {free} | {sum(1 for _, _, c, _ in g if c <= 5.0)} |')
    return '\n'.join(lines), maps


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _figures(grids: dict[str, Any], lat: list[dict[str, Any]], maps: dict[str, Any]) -> None:
    """The three figures of ``docs/img``: sensors, latency, stability map."""
    _sensor_figure(grids)
    _latency_figure(lat)
    _stability_figure(maps)


def _sensor_figure(grids: dict[str, Any]) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for col, vel in enumerate(('measured', 'difference')):
        for law, g in grids.items():
            for sigma, ls in ((0.0, '-'), (1e-4, '--')):
                pts = sorted((k[0], e, c) for k, e, c, _ in g if k[2] == vel and k[1] == sigma)
                x = [p[0] for p in pts]
                axes[0, col].plot(
                    x, [p[1] for p in pts], ls, marker='o', label=f'{LABELS[law]}, σ = {sigma:g}'
                )
                axes[1, col].plot(x, [max(p[2], 1e-2) for p in pts], ls, marker='o')
        axes[0, col].set_title(f'velocities {vel}')
        axes[0, col].set_ylabel('max |e| [rad] (worst joint)')
        axes[1, col].set_ylabel('chatter [jumps/s] (log; 0 drawn at 0.01)')
        axes[1, col].set_yscale('log')
        axes[1, col].set_xscale('log', base=2)
        axes[1, col].set_xlabel('encoder counts per revolution')
    axes[0, 0].legend(fontsize=7)
    fig.suptitle('Sim 1, 20 s: tracking and chatter against encoder resolution and noise')
    fig.tight_layout()
    fig.savefig(IMG / 'hardware_sensors.png', dpi=100)
    plt.close(fig)


def _latency_figure(lat: list[dict[str, Any]]) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    names = [f'{a:g}+{b:g}' for a, b in LATENCIES]
    x = np.arange(len(names))
    for i, law in enumerate(LAWS):
        rows = [
            next(
                r for r in lat if r['law'] == law and r['latency_ms'] == a and r['jitter_ms'] == b
            )
            for a, b in LATENCIES
        ]
        axes[0].bar(
            x + (i - 1) * 0.27, [r['max_abs_error_rad'] for r in rows], 0.27, label=LABELS[law]
        )
        axes[1].bar(
            x + (i - 1) * 0.27,
            [max(r['chattering_steps_per_s'], 1e-2) for r in rows],
            0.27,
            label=LABELS[law],
        )
    for a in axes:
        a.set_xticks(x, names, rotation=45)
        a.set_xlabel('latency + jitter [ms] (ε = 1 ms)')
    axes[0].set_ylabel('max |e| [rad]')
    axes[1].set_ylabel('chatter [jumps/s] (log; 0 drawn at 0.01)')
    axes[1].set_yscale('log')
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(IMG / 'hardware_latency.png', dpi=100)
    plt.close(fig)


def _stability_figure(maps: dict[str, Any]) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(
        len(maps), 3, figsize=(13, 3.4 * len(maps)), squeeze=False, constrained_layout=True
    )
    Js = sorted({k[0] for k, *_ in next(iter(maps.values()))})
    eps = sorted({k[1] for k, *_ in next(iter(maps.values()))})
    Ls = sorted({k[2] for k, *_ in next(iter(maps.values()))})
    for r, (name, g) in enumerate(maps.items()):
        look = {k: c for k, _, c, _ in g}
        for c, L in enumerate(Ls):
            z = np.array([[look.get((J, e, L), math.nan) for J in Js] for e in eps])
            ax = axes[r, c]
            im = ax.imshow(
                np.log10(np.maximum(z, 0.1)),
                origin='lower',
                cmap='RdYlGn_r',
                vmin=-1,
                vmax=3.3,
                aspect='auto',
            )
            for (i, j), v in np.ndenumerate(z):
                ax.text(j, i, f'{v:.0f}', ha='center', va='center', fontsize=7)
            ax.set_xticks(range(len(Js)), [f'{J:g}' for J in Js], fontsize=7)
            ax.set_yticks(range(len(eps)), [f'{e * 1e3:g}' for e in eps])
            ax.set_title(f'{name}: L = {L:g} H', fontsize=9)
            ax.set_xlabel('rotor inertia J [kg m²]', fontsize=8)
            ax.set_ylabel('ε [ms]')
    fig.colorbar(im, ax=axes, label='log10 chatter [jumps/s]')
    fig.savefig(IMG / 'hardware_stability.png', dpi=100)
    plt.close(fig)


def report(base: Path) -> str:
    """The tables; writes the figures."""
    sensors, grids = _sensor_table(base)
    lat_text, lat = _latency_table(base)
    stab, maps = _stability(base)
    _figures(grids, lat, maps)
    text = (
        f'### Sensors (Sim 1, 20 s)\n\n{sensors}\n\n### Latency (Sim 1, 20 s, ε = 1 ms)\n\n'
        f'{lat_text}\n\n### Stability map (J × ε × L, Sim 1, 20 s)\n\n{stab}\n'
    )
    if (base / 'gaps.json').exists():
        text += (
            f'\n### Irregular sample intervals (offline emulator, {GAP_S:g} s)\n\n'
            f'{_gap_table(base)}\n'
        )
    if (base / 'realtime.json').exists():
        text += f'\n### Real-time graphs\n\n{_realtime_table(base)}\n'
    return text


def main(argv: list[str] | None = None) -> int:
    """Entry point (module docstring)."""
    p = argparse.ArgumentParser(
        prog='python -m bench.hardware_study',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument('what', choices=('latency', 'gaps', 'stalls', 'realtime', 'report'))
    p.add_argument('dir', type=Path)
    p.add_argument('--workers', type=int, default=2)
    p.add_argument('--duration', type=float, default=10.0, help='realtime: seconds per run')
    p.add_argument('--repeats', type=int, default=1, help='realtime: rounds of every run')
    p.add_argument('--laws', nargs='+', choices=list(LAWS), help='latency: only these laws')
    p.add_argument(
        '--graphs',
        nargs='+',
        choices=('six processes', 'composed', 'driver process'),
        default=('six processes', 'composed'),
        help='realtime: which graphs',
    )
    p.add_argument(
        '--variants',
        nargs='+',
        choices=[*VARIANTS, *STALL_VARIANTS],
        default=('as shipped', 'no gap-aware steps, no TDE filter'),
        help='realtime: which variants of sim1_hardware',
    )
    p.add_argument(
        '--driver-priorities',
        nargs='+',
        type=int,
        help='realtime: the driver-process graph once per SCHED_FIFO priority of its driver, '
        'alternating (default: as shipped)',
    )
    p.add_argument(
        '--recorder-scheduling',
        nargs='+',
        choices=('fifo', 'nice'),
        help='realtime: the composed and driver graphs once per scheduling of the recorder, '
        "alternating: SCHED_FIFO below the manager's other threads (fifo) or normal "
        'scheduling at nice -10 on every CPU (nice); default: as shipped',
    )
    a = p.parse_args(argv)
    if a.what == 'latency':
        latency(a.dir, a.workers, a.laws)
    elif a.what == 'gaps':
        gaps(a.dir, a.workers)
    elif a.what == 'stalls':
        stalls(a.dir, a.workers)
    elif a.what == 'realtime':
        prios = tuple(a.driver_priorities or (None,))
        recs = tuple(a.recorder_scheduling or (None,))
        realtime(a.dir, a.duration, tuple(a.graphs), tuple(a.variants), a.repeats, prios, recs)
    else:
        print(report(a.dir))
    return 0


if __name__ == '__main__':
    sys.exit(main())
