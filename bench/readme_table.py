"""``python -m bench.readme_table BENCH.json``: the issue-20 figures of a bench run as Markdown.

Reads the JSON document ``python -m bench`` (``make bench``) printed -- the ``manager`` and
``topic_bridge`` sections -- and prints the compact table the README carries, each figure
with the target it is judged against (``bench/targets.json``). Sections not run show ``-``.
"""

from __future__ import annotations

import json
from pathlib import Path
import sys
from typing import Any

from bench.__main__ import _get


def _pct(x: Any) -> str:
    return '-' if x is None else f'{100 * float(x):.2f} %'


def _num(x: Any, unit: str = '', digits: int = 2) -> str:
    return '-' if x is None else f'{float(x):.{digits}f}{unit}'


def _met(doc: dict[str, Any], name: str) -> str:
    met = _get(doc, 'targets', name, 'met')
    return '-' if met is None else ('yes' if met else '**no**')


def _both(a: str, b: str) -> str:
    """The verdict of two figures judged together: no if either is no, yes if both are."""
    if '**no**' in (a, b):
        return '**no**'
    return 'yes' if a == b == 'yes' else '-'


def _judged(value: Any, limit: float, upper: bool) -> str:
    """A target bench/targets.json does not hold, judged here."""
    if value is None:
        return '-'
    return 'yes' if (value <= limit if upper else value >= limit) else '**no**'


def _rt(doc: dict[str, Any], hw: str) -> tuple[str, str, str, str]:
    rt = _get(doc, 'manager', 'realtime', hw) or {}
    joints = (rt.get('per_joint') or {}).values()
    err = max((j['max_abs_error_ratio_to_lockstep'] for j in joints), default=None)
    chat = max((j['chattering_steps_per_s'] for j in joints), default=None)
    return (
        _pct(rt.get('served_fraction')),
        _num(rt.get('latency_p99_ms'), ' ms', 3),
        _num(err, '×'),
        _num(chat, '/s'),
    )


def table(doc: dict[str, Any]) -> str:
    """The Markdown table (module docstring)."""
    ls = _get(doc, 'manager', 'lockstep') or {}
    sim = _get(ls, 'simulate', 'whole_command_wall_s')
    rows = ['| figure (issue 20) | measured | target | met |', '|---|---|---|---|']
    for who, key, target, name in (
        ('manager', 'ratio_manager_over_simulate', '≤ 2×', 'manager_lockstep_ratio'),
        (
            'six processes',
            'ratio_six_processes_over_simulate',
            '≤ 4×',
            'six_processes_lockstep_ratio',
        ),
    ):
        part = 'manager' if who == 'manager' else 'six_processes'
        rows.append(
            f'| lockstep {_num(ls.get("duration_s"), " s", 0)}, whole command, {who} '
            f'/ `fjr simulate` | {_num(_get(ls, part, "whole_command_wall_s"), " s", 1)}'
            f' / {_num(sim, " s", 1)} = **{_num(ls.get(key), "×")}** (CPU '
            f'{_num(ls.get(key.replace("ratio_", "cpu_ratio_")), "×")}) | {target} | '
            f'{_met(doc, name)} |'
        )
    rows.append(
        f'| … manager bag ≡ `fjr simulate` (loop topics, byte for byte) | '
        f'{_get(ls, "manager", "bit_identical_to_simulate")} | True | '
        f'{"yes" if _get(ls, "manager", "bit_identical_to_simulate") else "-"} |'
    )
    for hw, label, prefix, limits in (
        (
            'simplant',
            'manager + fjr/SimPlant, real time',
            'manager_rt',
            ('≥ 99.9 %', '≤ 0.3 ms', '≤ 1.02×', 'no chatter'),
        ),
        (
            'udp_board',
            'manager + user class (UDP board), real time',
            'manager_udp',
            ('≥ 99 %', '≤ 1.5× ping-pong p99', '≤ 1.25×', '≤ 5/s'),
        ),
    ):
        served, p99, err, chat = _rt(doc, hw)
        dur = _num(_get(doc, 'manager', 'realtime', 'duration_s'), ' s', 0)
        for what, value, limit, t in (
            ('served', served, limits[0], 'served'),
            ('p99 sample→command', p99, limits[1], 'latency_p99'),
            ('max \\|e\\| / lockstep', err, limits[2], 'error_ratio'),
            ('chatter (jumps > 2 V)', chat, limits[3], 'chatter'),
        ):
            rows.append(
                f'| {label} {dur}: {what} | {value} | {limit} | {_met(doc, f"{prefix}_{t}")} |'
            )
    tb = _get(doc, 'topic_bridge') or {}
    mgr = tb.get('manager_realtime') or {}
    answered, ratio = mgr.get('answered_fraction'), tb.get('ratio_p99_manager_over_pingpong_mean')
    rows.append(
        f'| manager + fjr/TopicBridge + driver process, real time: answered | '
        f'{_pct(answered)} | ≥ 99 % | {_judged(answered, 0.99, False)} |'
    )
    rows.append(
        f'| … p99 sample→command | '
        f'{_num(_get(mgr, "sample_to_command_ms", "p99_ms"), " ms", 3)} = '
        f'{_num(ratio, "×")} the ping-pong p99 | ≤ 1.5× | {_judged(ratio, 1.5, True)} |'
    )
    comb = tb.get('manager_realtime_combined')
    if comb:  # the bridge's joint_commands_topic: one command message per answer
        c_ratio = tb.get('ratio_p99_manager_combined_over_pingpong_mean')
        c_met = _both(
            _judged(comb.get('answered_fraction'), 0.99, False), _judged(c_ratio, 1.5, True)
        )
        rows.append(
            f'| … one combined command per answer (`joint_commands_topic`): answered, p99 '
            f'sample→command | {_pct(comb.get("answered_fraction"))}, '
            f'{_num(_get(comb, "sample_to_command_ms", "p99_ms"), " ms", 3)} = '
            f'{_num(c_ratio, "×")} the ping-pong p99 | ≥ 99 %, ≤ 1.5× | '
            f'{c_met} |'
        )
    return '\n'.join(rows)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or args[0] in ('-h', '--help'):
        print(__doc__.strip())
        return 0 if args and args[0] in ('-h', '--help') else 2
    print(table(json.loads(Path(args[0]).read_text())))
    return 0


if __name__ == '__main__':
    sys.exit(main())
