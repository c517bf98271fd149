"""What a reference window costs the lockstep round trip (docs/contract.md § 11).

``python -m bench.window_cost [--duration S] [--window-s W] [--typed-reference]`` starts the
three controllers and the trajectory node of Sim 1 in lockstep as processes of their own (as
``test/test_driver.py`` does) and runs ``examples/hardware_driver.py`` against them; it prints
one JSON line: the median round trip per step (sample k published → every joint's command for
it, on the driver's steady clock) and the round trips of the steps around each window
boundary jW. ``--typed-reference`` makes the driver deserialise ``/reference`` windows in
Python (a typed subscription) instead of reading their stamp raw. The caller's environment
must give a ROS_DOMAIN_ID of its own (``fjr domain -- python -m bench.window_cost``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile

from bench.common import stop_processes

ROOT = Path(__file__).resolve().parents[1]
DRIVER = ROOT / 'examples' / 'hardware_driver.py'
JOINTS = ('joint1', 'joint2', 'joint3')


def _driver_main(args: argparse.Namespace) -> int:
    """The driver role: the example driver, its summary extended by the per-step figures."""
    spec = importlib.util.spec_from_file_location('hardware_driver', DRIVER)
    hd = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(hd)
    base = hd.Driver.summary
    w = round(args.window_s / 0.001)

    def summary(self):  # noqa: ANN001, ANN202 - the example's method, extended
        out = base(self)
        rt = self.round_trip
        out['median_round_trip_ms'] = round(1e3 * statistics.median(rt), 3) if rt else None
        out['around_boundaries_ms'] = {  # steps jW - 1 … jW + 3
            str(k): [round(1e3 * x, 3) for x in rt[k - 1 : k + 4]] for k in range(w, len(rt), w)
        }
        return out

    hd.Driver.summary = summary
    if args.typed_reference:

        def on_reference(self, msg):  # noqa: ANN001, ANN202 - a typed window, deserialised
            if self.reference_t0 is None:
                self.reference_t0 = msg.header.stamp.sec * hd.NS + msg.header.stamp.nanosec

        hd.Driver.on_reference = on_reference
        real = hd.Driver.create_subscription

        def create_subscription(self, msg_type, topic, callback, qos, **kw):  # noqa: ANN001,ANN202
            if topic == '/reference':
                kw.pop('raw', None)
            return real(self, msg_type, topic, callback, qos, **kw)

        hd.Driver.create_subscription = create_subscription
    sys.argv = [str(DRIVER), '--mode', 'lockstep', '--duration', str(args.duration)]
    return hd.main()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m bench.window_cost', description=__doc__)
    ap.add_argument('role', nargs='?', default='graph', choices=('graph', 'driver'))
    ap.add_argument('--duration', type=float, default=3.0, help='simulated run length [s]')
    ap.add_argument('--window-s', type=float, default=0.5, help="the trajectory's window_s")
    ap.add_argument('--typed-reference', action='store_true')
    args = ap.parse_args(argv)
    if args.role == 'driver':
        return _driver_main(args)
    from fjr_msgs_py.contract import controller_node_name
    from fjr_sim.scenario import load_scenario, write_params_file

    params = load_scenario('sim1').node_params_for_graph()
    for j in JOINTS:
        params[controller_node_name(j)].update(joint=j, mode='lockstep', min_command_subscribers=1)
    params['trajectory'].update(mode='lockstep', window_s=args.window_s)
    tmp = Path(tempfile.mkdtemp(prefix='fjr-window-cost-'))
    pfile = write_params_file(params, tmp / 'params.yaml')
    nodes = [(controller_node_name(j), 'fjr_controller.node') for j in JOINTS] + [
        ('trajectory', 'fjr_controller.trajectory_node')
    ]
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                '-m',
                module,
                '--ros-args',
                '--params-file',
                str(pfile),
                '-r',
                f'__node:={name}',
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for name, module in nodes
    ]
    try:
        cmd = [
            sys.executable,
            '-m',
            'bench.window_cost',
            'driver',
            '--duration',
            str(args.duration),
            '--window-s',
            str(args.window_s),
        ]
        if args.typed_reference:
            cmd.append('--typed-reference')
        out = subprocess.run(
            cmd, capture_output=True, text=True, timeout=600, env=dict(os.environ)
        )
    finally:
        stop_processes(procs)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
    if out.returncode != 0 or not lines:
        print(out.stderr[-3000:], file=sys.stderr)
        return 1
    s = json.loads(lines[-1])
    print(
        json.dumps(
            {
                'window_s': args.window_s,
                'typed_reference': args.typed_reference,
                'steps': s['published'],
                'median_round_trip_ms': s['median_round_trip_ms'],
                'around_boundaries_ms': s['around_boundaries_ms'],
                'load_average': list(os.getloadavg()),
            }
        )
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
