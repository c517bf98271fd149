"""``make soak``: the real-time controller manager with fjr/SimPlant at 1 kHz, recorded, long.

``python -m bench.soak [--duration S] [--window S] [--out DIR]`` (defaults 3600 s, 300 s)
runs ``fjr run sim1 --composed --realtime --no-report`` (error thresholds off: the soak
reports, it does not stop) and prints one JSON document. Per window of ``--window`` seconds
of the run (wall time since step 0): the served fraction (from the cumulative counters in
the manager's last progress line of the window), the p99 sample→command latency (the largest
p99 of the window's progress lines, each over its ``progress_period_s`` ≤ 100 s of steps: an
upper bound of the window's p99), the manager process's resident memory and the bag's size
(both sampled by this script when the manager logs its progress, within ``POLL_S``), and the
CPU time the hypervisor stole from each vCPU (``/proc/stat``). Then the targets of issue 23
judged: p99 of the last window ≤ 1.2× the first, RSS growth ≤ 20 MB, served ≥ 99.9 % in
every window, the bag holding every served sample (its ``metadata.yaml`` counts: samples and
commands per joint ≥ served periods). The machine may be shared: ``load_average`` says how
loaded it was.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time
from typing import Any

import yaml

from bench.common import steal_s_per_cpu
from bench.manager_bench import NO_THRESHOLDS

#: Poll period [s] of the manager's log, its memory and the bag's size.
POLL_S = 0.5
#: Limits of issue 23.
P99_RATIO_MAX, RSS_GROWTH_MB_MAX, SERVED_MIN = 1.2, 20.0, 0.999
_PROGRESS = re.compile(
    r't = [\d.]+ s, ([\d.]+) s wall; served (\d+) of (\d+) periods, (\d+) missed; '
    r'latency p99 ([\d.]+) ms'
)


def _rss_mb(pid: int) -> float:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    return float('nan')


def _dir_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.glob('*') if f.is_file()) if path.exists() else 0


def _manager_pid(parent: int) -> int | None:
    for d in Path('/proc').iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / 'cmdline').read_bytes()
                if (
                    b'fjr_manager.node' in cmd
                    and f'{parent}'.encode()
                    in (d / 'stat').read_bytes().split(b')')[-1].split()[1]
                ):
                    return int(d.name)
            except (OSError, IndexError):
                continue
    return None


def _progress(text: str) -> list[dict[str, float]]:
    """The manager's real-time progress lines: wall time and cumulative counters."""
    return [
        {
            'wall_s': float(m[0]),
            'served_periods': float(m[1]),
            'periods': float(m[2]),
            'missed_periods': float(m[3]),
            'latency_p99_ms': float(m[4]),
        }
        for m in _PROGRESS.findall(text)
    ]


def _bag_counts(bag: Path) -> dict[str, int]:
    """Messages per topic from the bag's ``metadata.yaml`` (written when it is finalised)."""
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {
        t['topic_metadata']['name']: int(t['message_count'])
        for t in meta['topics_with_message_count']
    }


def soak(duration: float, window: float, out: Path) -> dict[str, Any]:
    """Run the soak into ``out`` and return the report (module docstring)."""
    progress = min(window, 100.0)
    sets = [f'{k}={v}' for k, v in {**NO_THRESHOLDS, 'progress_period_s': progress}.items()]
    argv = [
        sys.executable,
        '-m',
        'fjr_bringup.cli',
        'run',
        'sim1',
        '--composed',
        '--realtime',
        '--no-report',  # the figures come from the manager's reports, not a read-back
        # one progress period more, so that the last window ends with a progress report
        '--duration',
        str(duration + progress),
        '--out',
        str(out),
    ]
    for s in sets:
        argv += ['--manager-set', s]
    steal0 = steal_s_per_cpu()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log_path = out / 'logs' / 'controller_manager.log'
    samples: list[dict[str, float]] = []  # at each progress line: wall, rss, bag bytes
    pid, seen = None, 0
    while proc.poll() is None:
        time.sleep(POLL_S)  # a benchmark's sampling clock, not a synchronisation
        pid = pid or _manager_pid(proc.pid)
        if pid is None or not log_path.exists():
            continue
        lines = _progress(log_path.read_text(errors='replace'))
        for line in lines[seen:]:
            try:
                samples.append(
                    {
                        'wall_s': line['wall_s'],
                        'rss_mb': _rss_mb(pid),
                        'bag_bytes': _dir_bytes(out / 'bag'),
                        'steal_s': steal_s_per_cpu(),
                    }
                )
            except OSError:
                pass
        seen = len(lines)
    text = proc.communicate()[0]
    reports = _progress(log_path.read_text(errors='replace'))
    final = re.search(r'(\d+) of (\d+) periods served', text)
    windows = []
    n_windows = int(duration // window + 1e-9)
    prev = {'served_periods': 0.0, 'periods': 0.0}

    def window_of(wall_s: float) -> int:
        """The window of a report made at ``wall_s`` (≈ i · progress_period_s)."""
        return int(round(wall_s / progress) * progress / window - 1e-9)

    for w in range(n_windows):
        lo, hi = w * window, (w + 1) * window
        inside = [r for r in reports if window_of(r['wall_s']) == w]
        at = [s for s in samples if window_of(s['wall_s']) == w]
        if not inside:
            continue
        last = inside[-1]
        served = last['served_periods'] - prev['served_periods']
        periods = last['periods'] - prev['periods']
        prev = {'served_periods': last['served_periods'], 'periods': last['periods']}
        steal = at[-1]['steal_s'] if at else steal0
        windows.append(
            {
                'window': w,
                'wall_s': [lo, hi],
                'periods': int(periods),
                'served_fraction': served / periods if periods else 0.0,
                'missed_periods': int(periods - served),
                'latency_p99_ms': max(r['latency_p99_ms'] for r in inside),
                'rss_mb': at[-1]['rss_mb'] if at else None,
                'bag_mb': at[-1]['bag_bytes'] / 2**20 if at else None,
                # CPU time the hypervisor took from each vCPU in the window (a VM's host)
                'steal_ms_per_cpu': [round(1e3 * (b - a), 1) for a, b in zip(steal0, steal)],
            }
        )
        steal0 = steal
    served, steps = (int(final[1]), int(final[2])) if final else (0, 0)
    counts = _bag_counts(out / 'bag')
    commands = [n for t, n in sorted(counts.items()) if t.endswith('/voltage_command')]
    samples_in_bag = counts.get('/joint_states', 0)
    rss = [w['rss_mb'] for w in windows if w['rss_mb'] is not None]
    judged = {
        'p99_last_over_first': (
            windows[-1]['latency_p99_ms'] / windows[0]['latency_p99_ms']
            if len(windows) > 1
            else None
        ),
        'rss_growth_mb': rss[-1] - rss[0] if len(rss) > 1 else None,
        'served_min': min(w['served_fraction'] for w in windows) if windows else None,
        'bag_samples': samples_in_bag,
        'served_periods': served,
        'periods': steps,
        'bag_commands_per_joint': commands,
    }
    judged['met'] = {
        'p99_ratio': judged['p99_last_over_first'] is not None
        and judged['p99_last_over_first'] <= P99_RATIO_MAX,
        'rss_growth': judged['rss_growth_mb'] is not None
        and judged['rss_growth_mb'] <= RSS_GROWTH_MB_MAX,
        'served': judged['served_min'] is not None and judged['served_min'] >= SERVED_MIN,
        # one sample per served period; a command per joint for every one
        'bag_holds_every_served_sample': bool(commands)
        and samples_in_bag >= served
        and min(commands) >= served,
    }
    return {
        'duration_s': duration,
        'window_s': window,
        'exit_code': proc.returncode,
        'last_line': text.strip().splitlines()[-1] if text.strip() else '',
        'load_average': os.getloadavg(),
        'cpus': os.cpu_count(),
        'windows': windows,
        'judged': judged,
        'limits': {
            'p99_last_over_first': P99_RATIO_MAX,
            'rss_growth_mb': RSS_GROWTH_MB_MAX,
            'served_min': SERVED_MIN,
        },
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point: the JSON report on stdout."""
    ap = argparse.ArgumentParser(prog='python -m bench.soak', description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=3600.0, help='run length [s]')
    ap.add_argument('--window', type=float, default=300.0, help='window length [s]')
    ap.add_argument('--out', type=Path, default=None, help='run directory (default: a temp)')
    a = ap.parse_args(argv)
    if a.duration <= 0 or a.window <= 0 or a.window > a.duration:
        ap.error('need 0 < --window <= --duration')
    if a.out is None:
        a.out = Path(tempfile.mkdtemp(prefix='fjr-soak-')) / 'run'
    print(json.dumps(soak(a.duration, a.window, a.out), indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
