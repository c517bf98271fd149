"""The hardware-law study of docs/hardware_law.md (``make hardware-study``).

``python -m bench.hardware_study latency DIR [--workers N]``: the latency runs (Sim 1, 20 s,
the offline latency emulator) of the paper's law (ideal sensors), the hardware law
(``sim1_hardware``: realistic sensors) and the composite baseline (realistic sensors), into
``DIR/latency.json``.

``python -m bench.hardware_study report DIR``: the Markdown tables (stdout) and the figures
``docs/img/hardware_{sensors,latency,stability}.png`` from what ``make hardware-study`` wrote
into DIR (``sensors-<law>/results.csv``, ``latency.json``, ``stability-<law>/results.csv``).
Every number printed is one of those measured values.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import math
from pathlib import Path
import sys
import tempfile
from typing import Any

import numpy as np

from fjr_report.study_report import joints_of, worst
from fjr_study.sweep import read_results

#: law -> (scenario, --set overrides): the three laws of the study.
REALISTIC = ('sensor.encoder_counts_per_rev=16384', 'sensor.noise_rad=1e-4',
             'sensor.velocity=difference')
LAWS: dict[str, tuple[str, tuple[str, ...]]] = {
    'paper': ('sim1', ()),
    'hardware': ('sim1_hardware', ()),
    'composite': ('sim1', ('controller=composite', *REALISTIC)),
}
LABELS = {'paper': "paper's law", 'hardware': 'hardware law', 'composite': 'composite'}
#: (latency, jitter) [ms] of the latency study.
LATENCIES = [(0.0, 0.0), (0.2, 0.0), (0.4, 0.0), (0.6, 0.0), (0.8, 0.0), (1.0, 0.0),
             (0.2, 0.6), (0.5, 0.5), (0.0, 1.0)]
CHATTER_FREE = 1.0
IMG = Path(__file__).resolve().parents[1] / 'docs' / 'img'


def _latency_run(job: tuple[str, float, float]) -> dict[str, Any]:
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import LatencyModel, simulate

    law, lat, jit = job
    sid, sets = LAWS[law]
    model = LatencyModel(latency_s=lat / 1e3, jitter_s=jit / 1e3) if lat or jit else None
    with tempfile.TemporaryDirectory() as tmp:
        m = simulate(load_scenario(sid, sets), Path(tmp), latency=model, bag=False).metrics
    js = m['joints'].values()
    return {'law': law, 'latency_ms': lat, 'jitter_ms': jit,
            'max_abs_error_rad': max(j['max_abs_error_rad'] for j in js),
            'chattering_steps_per_s': max(j['chattering_steps_per_s'] for j in js),
            'saturated_fraction': max(j['saturated_fraction'] for j in js)}


def latency(out: Path, workers: int) -> None:
    """Run the latency study into ``out/latency.json``."""
    jobs = [(law, lat, jit) for law in LAWS for lat, jit in LATENCIES]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_latency_run, jobs))
    out.mkdir(parents=True, exist_ok=True)
    (out / 'latency.json').write_text(json.dumps(rows, indent=2))


def _grid(path: Path, keys: list[str]) -> list[tuple[tuple[Any, ...], float, float, float]]:
    rows = read_results(path)
    js = joints_of(rows)
    return [(tuple(r[k] for k in keys), worst(r, 'max_abs_error_rad', js),
             worst(r, 'chattering_steps_per_s', js), worst(r, 'saturated_fraction', js))
            for r in rows]


SENSOR_KEYS = ['sensor.encoder_counts_per_rev', 'sensor.noise_rad', 'sensor.velocity']
STAB_KEYS = ['motor.rotor_inertia_kgm2', 'control_period_s', 'motor.inductance_h']


def _sensor_table(base: Path) -> tuple[str, dict[str, list[Any]]]:
    grids = {law: _grid(base / f'sensors-{law}' / 'results.csv', SENSOR_KEYS) for law in LAWS}
    lines = ['| counts/rev | σ [rad] | velocity | ' + ' | '.join(
        f'{LABELS[law]}: max \\|e\\| [rad] / chatter [1/s] / sat. [%]' for law in LAWS) + ' |',
        '|---|---|---|' + '---|' * len(LAWS)]
    for i, (key, *_rest) in enumerate(grids['paper']):
        cells = [f'{g[i][1]:.4f} / {g[i][2]:.1f} / {100 * g[i][3]:.1f}' for g in grids.values()]
        lines.append(f'| {int(key[0])} | {key[1]:g} | {key[2]} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines), grids


def _latency_table(base: Path) -> tuple[str, list[dict[str, Any]]]:
    rows = json.loads((base / 'latency.json').read_text())
    lines = ['| latency + jitter [ms] | ' + ' | '.join(
        f'{LABELS[law]}: max \\|e\\| [rad] / chatter [1/s]' for law in LAWS) + ' |',
        '|---|' + '---|' * len(LAWS)]
    for lat, jit in LATENCIES:
        cells = []
        for law in LAWS:
            r = next(x for x in rows if x['law'] == law and x['latency_ms'] == lat
                     and x['jitter_ms'] == jit)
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


def _figures(grids: dict[str, Any], lat: list[dict[str, Any]], maps: dict[str, Any]) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for col, vel in enumerate(('measured', 'difference')):
        for law, g in grids.items():
            for sigma, ls in ((0.0, '-'), (1e-4, '--')):
                pts = sorted((k[0], e, c) for k, e, c, _ in g if k[2] == vel and k[1] == sigma)
                x = [p[0] for p in pts]
                axes[0, col].plot(x, [p[1] for p in pts], ls, marker='o',
                                  label=f'{LABELS[law]}, σ = {sigma:g}')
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

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    names = [f'{a:g}+{b:g}' for a, b in LATENCIES]
    x = np.arange(len(names))
    for i, law in enumerate(LAWS):
        rows = [next(r for r in lat if r['law'] == law and r['latency_ms'] == a
                     and r['jitter_ms'] == b) for a, b in LATENCIES]
        axes[0].bar(x + (i - 1) * 0.27, [r['max_abs_error_rad'] for r in rows], 0.27,
                    label=LABELS[law])
        axes[1].bar(x + (i - 1) * 0.27, [max(r['chattering_steps_per_s'], 1e-2) for r in rows],
                    0.27, label=LABELS[law])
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

    fig, axes = plt.subplots(len(maps), 3, figsize=(13, 3.4 * len(maps)), squeeze=False,
                             constrained_layout=True)
    Js = sorted({k[0] for k, *_ in next(iter(maps.values()))})
    eps = sorted({k[1] for k, *_ in next(iter(maps.values()))})
    Ls = sorted({k[2] for k, *_ in next(iter(maps.values()))})
    for r, (name, g) in enumerate(maps.items()):
        look = {k: c for k, _, c, _ in g}
        for c, L in enumerate(Ls):
            z = np.array([[look.get((J, e, L), math.nan) for J in Js] for e in eps])
            ax = axes[r, c]
            im = ax.imshow(np.log10(np.maximum(z, 0.1)), origin='lower', cmap='RdYlGn_r',
                           vmin=-1, vmax=3.3, aspect='auto')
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
    return (f'### Sensors (Sim 1, 20 s)\n\n{sensors}\n\n### Latency (Sim 1, 20 s, ε = 1 ms)\n\n'
            f'{lat_text}\n\n### Stability map (J × ε × L, Sim 1, 20 s)\n\n{stab}\n')


def main(argv: list[str] | None = None) -> int:
    """Entry point (module docstring)."""
    p = argparse.ArgumentParser(prog='python -m bench.hardware_study', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('what', choices=('latency', 'report'))
    p.add_argument('dir', type=Path)
    p.add_argument('--workers', type=int, default=2)
    a = p.parse_args(argv)
    if a.what == 'latency':
        latency(a.dir, a.workers)
    else:
        print(report(a.dir))
    return 0


if __name__ == '__main__':
    sys.exit(main())
