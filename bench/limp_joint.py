"""``python -m bench.limp_joint [SCENARIO ...]``: can the other joints stay under control
when one joint's state is lost?

For each joint k of each scenario (default ``sim1``), the offline control loop
(:class:`fjr_manager.loop.ControlLoop`, fjr/SimPlant, the scenario's laws) runs
``--duration`` s three ways: healthy; joint k at 0 V from ``--loss`` s on while the others
stay controlled (what ``on_fault: hold_joint`` does); every motor at 0 V from then on.
Prints one JSON line per case: the largest tracking error |θ - θd| [rad] and speed |θ̇|
[rad/s] of each joint after the loss, or the divergence. Physics only, no timing: the
figures are the same on any machine.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from fjr_controller.trajectory import window_points
from fjr_hardware.interface import JointInputs
from fjr_manager.controllers import LawController, SharedReference
from fjr_manager.loop import ControlLoop
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.reference import ReferenceTrack, grid_window
from fjr_plant.hardware import SimPlant
from fjr_robot.errors import PlantDivergedError
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import loop_settings


class _Cut:
    """A law controller whose joint answers 0 V from ``from_ns`` on when ``cut``."""

    def __init__(self, inner: LawController, cut: bool, from_ns: int) -> None:
        self.inner, self.cut, self.from_ns = inner, cut, from_ns

    def reference(self, stamp_ns: int) -> tuple[float, float] | None:
        return self.inner.reference(stamp_ns)

    def update(
        self, inputs: JointInputs, reference: tuple[float, float], dt: float
    ) -> float | None:
        if self.cut and inputs.stamp >= self.from_ns:
            return 0.0
        return self.inner.update(inputs, reference, dt)


def run_case(name: str, cut: list[bool], loss_s: float, duration_s: float) -> dict[str, Any]:
    """One run; ``cut[j]``: joint j at 0 V from ``loss_s`` on."""
    sc = load_scenario(name)
    eps, names = sc.control_period, sc.joint_names
    pns = period_ns(eps)
    track = ReferenceTrack(names)
    shared = SharedReference(track)
    ctrls = [
        _Cut(LawController(sc.law(j), shared, i), cut[i], round(loss_s * 1e9))
        for i, j in enumerate(names)
    ]
    loop = ControlLoop(SimPlant.from_params(sc.plant_params(), eps), ctrls, period_ns=pns, eps=eps)
    traj, (w, _) = sc.trajectory_params(), loop_settings(sc)
    next_window, err, speed = 0, np.zeros(len(names)), np.zeros(len(names))
    for k in range(round(duration_s / eps)):
        while next_window <= k // w + 1:
            pos, vel = window_points(traj, next_window * w, w + 1, eps)
            track.add(grid_window(0, names, next_window * w, pns, pos, vel))
            next_window += 1
        try:
            s = loop.read(k * pns)
        except PlantDivergedError as exc:
            return {'diverged_at_s': k * eps, 'error': str(exc)}
        if k * eps >= loss_s:
            ref = np.array([c.inner.reference(k * pns) or (np.nan, 0.0) for c in ctrls])[:, 0]
            err = np.maximum(err, np.abs(s.theta - ref))
            speed = np.maximum(speed, np.abs(s.theta_dot))
        loop.update()
        loop.write(k * pns)
    return {
        'max_abs_error_rad': np.round(err, 4).tolist(),
        'max_abs_speed_rad_per_s': np.round(speed, 3).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(
        prog='python -m bench.limp_joint', description=__doc__.split('\n\n')[1]
    )
    ap.add_argument('scenarios', nargs='*', default=['sim1'])
    ap.add_argument('--loss', type=float, default=2.0, help='when the state is lost [s]')
    ap.add_argument('--duration', type=float, default=6.0, help='simulated s per run')
    args = ap.parse_args(argv)
    for name in args.scenarios:
        names = list(load_scenario(name).joint_names)
        n = len(names)
        for lost in range(n):
            for case, cut in (
                ('healthy', [False] * n),
                ('lost_joint_at_0_v', [j == lost for j in range(n)]),
                ('every_motor_at_0_v', [True] * n),
            ):
                if case == 'healthy' and lost:
                    continue
                print(
                    json.dumps(
                        {
                            'scenario': name,
                            'lost_joint': names[lost],
                            'case': case,
                            **run_case(name, cut, args.loss, args.duration),
                        }
                    ),
                    flush=True,
                )
    return 0


if __name__ == '__main__':
    sys.exit(main())
