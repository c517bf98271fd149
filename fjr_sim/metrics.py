"""Metrics of SPEC §5, computed from recorded data only (a :class:`~fjr_bag.bag_read.Run`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from fjr_bag.bag_read import Run, controlled_span
from fjr_bag.errors import BagError
from fjr_msgs_py.chatter import CHATTER_FROM_S, CHATTER_JUMP_V
from fjr_msgs_py.controller_params_gen import ControllerNodeParams

#: Start of the "after the transient" window [s].
SETTLED_FROM_S = 5.0
#: A windowed metric needs a window this long [s]; a shorter run leaves it not judged (NaN).
MIN_WINDOW_S = 1.0
#: Relative tolerance for "|v| = u_max" (saturated).
SATURATION_RTOL = 1e-12


def tracking_error(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """Joint error e = θd − θ on the stamps that have both a state and a reference.

    Returns
    -------
    t : ndarray, shape (N,) [s]
        Time since the first plant sample (lockstep stamps start at 0; real-time stamps are
        wall-clock times).
    e : ndarray, shape (N, n) [rad]
    """
    common, i_state, i_ref = np.intersect1d(
        np.round(run.t * 1e9).astype(np.int64),
        np.round(run.t_ref * 1e9).astype(np.int64),
        return_indices=True,
    )
    if common.size == 0:
        raise BagError(f'{run.path}: no reference stamp matches a joint-state stamp')
    t0 = int(np.round(run.t[0] * 1e9)) if run.t.size else 0
    return (common - t0) / 1e9, run.theta_d[i_ref] - run.theta[i_state]


def joint_metrics(run: Run) -> dict[str, dict[str, float]]:
    """Per-joint metrics of SPEC §5, keyed by joint name.

    Keys: ``max_abs_error_rad``, ``max_abs_error_after_5s_rad``, ``rms_error_rad``,
    ``final_abs_error_rad``, ``initial_max_abs_error_rad`` (t < 1 s),
    ``max_abs_voltage_v``, ``saturated_fraction``, ``chattering_steps_per_s``,
    ``max_abs_joint_torque_nm``, ``max_abs_current_a``, ``max_abs_motor_velocity_rad_per_s``.
    """
    t, e = tracking_error(run)
    u_max = run.info.get('u_max_v', {})
    out: dict[str, dict[str, float]] = {}
    end = float(t[-1]) if t.size else 0.0
    # a window shorter than MIN_WINDOW_S (a 5 s run's t >= 5 s holds one sample) is not judged
    late = (t >= SETTLED_FROM_S - 1e-12) & (end - SETTLED_FROM_S >= MIN_WINDOW_S - 1e-12)
    early = (t < CHATTER_FROM_S - 1e-12) & (end >= CHATTER_FROM_S - 1e-12)
    for j, name in enumerate(run.joint_names):
        ej = e[:, j]
        v = run.voltage[:, j] if run.voltage.size else np.zeros(0)
        umax = float(u_max.get(name, np.nan))
        sat = (np.abs(np.abs(v) - umax) <= SATURATION_RTOL * umax) if v.size else np.zeros(0)
        tv = run.t_cmd - (run.t[0] if run.t.size else 0.0)
        out[name] = {
            'max_abs_error_rad': float(np.max(np.abs(ej))),
            'max_abs_error_after_5s_rad': (
                float(np.max(np.abs(ej[late]))) if late.any() else float('nan')
            ),
            'rms_error_rad': float(np.sqrt(np.mean(ej**2))),
            'final_abs_error_rad': float(abs(ej[-1])),
            'initial_max_abs_error_rad': (
                float(np.max(np.abs(ej[early]))) if early.any() else float('nan')
            ),
            'max_abs_voltage_v': float(np.max(np.abs(v))) if v.size else float('nan'),
            'saturated_fraction': float(np.mean(sat)) if v.size else float('nan'),
            'chattering_steps_per_s': chattering_index(tv, v),
            'max_abs_joint_torque_nm': float(np.max(np.abs(run.joint_torque[:, j]))),
            'max_abs_current_a': float(np.nanmax(np.abs(run.current[:, j]))),
            'max_abs_motor_velocity_rad_per_s': float(np.max(np.abs(run.theta_m_dot[:, j]))),
        }
    return out


def chattering_index(t: np.ndarray, v: np.ndarray) -> float:
    """The chattering index of SPEC §5: steps per second with a jump > CHATTER_JUMP_V.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Command times since the run's start [s].
    v : ndarray, shape (N,)
        One motor's voltage [V].

    Returns
    -------
    float
        Jumps |v_k − v_{k−1}| > :data:`CHATTER_JUMP_V` with t_k ≥ :data:`CHATTER_FROM_S`,
        per second of the window [1/s]; NaN (not judged) when the window is shorter than
        :data:`MIN_WINDOW_S`.
    """
    win = t >= CHATTER_FROM_S - 1e-12
    jumps = np.abs(np.diff(v)) > CHATTER_JUMP_V if v.size > 1 else np.zeros(0, bool)
    jumps_win = jumps[win[1:]] if v.size > 1 else jumps
    span = chatter_span(t[-1]) if t.size else np.nan
    return float(np.sum(jumps_win) / span) if np.isfinite(span) else float('nan')


def chatter_span(t_end: float) -> float:
    """The chattering window [1 s, ``t_end``] [s], or NaN when shorter than MIN_WINDOW_S."""
    span = float(t_end) - CHATTER_FROM_S
    return span if span >= MIN_WINDOW_S - 1e-12 else float('nan')


def all_finite(run: Run) -> bool:
    """True when every recorded state, reference and command value is finite."""
    arrays = [
        run.theta,
        run.theta_dot,
        run.theta_m,
        run.theta_m_dot,
        run.current,
        run.joint_torque,
        run.voltage,
        run.theta_d,
    ]
    return all(bool(np.all(np.isfinite(a))) for a in arrays if a.size)


def run_metrics(run: Run) -> dict[str, Any]:
    """Everything ``metrics.json`` holds for one run, over its controlled span.

    :func:`~fjr_bag.bag_read.controlled_span`: ``samples_before_first_command`` and
    ``samples_after_last_command`` are there only when samples were left out.
    """
    run, before, after = controlled_span(run)
    t, _ = tracking_error(run)
    return {
        'scenario': run.info.get('scenario'),
        'controller': controller_of(run.info),
        'mode': run.info.get('mode'),
        'control_period_s': run.info.get('control_period_s'),
        'duration_s': float(t[-1]) if t.size else 0.0,
        'samples': int(run.t.size),
        'all_finite': all_finite(run),
        'u_max_v': dict(run.info.get('u_max_v', {})),
        'motor_velocity_bound_rad_per_s': motor_velocity_bound(run.info),
        'joints': joint_metrics(run),
        # what differs from the scenario's files (run labels name it), only when something does
        **({'overrides': list(run.info['overrides'])} if run.info.get('overrides') else {}),
        **({'latency': dict(run.info['latency'])} if run.info.get('latency') else {}),
        **({'samples_before_first_command': before} if before else {}),
        **({'samples_after_last_command': after} if after else {}),
    }


def motor_velocity_bound(info: dict[str, Any]) -> dict[str, float]:
    """The paper's bound (30) on |θ̇m|: (u_max + φmax) / kb [rad/s], per joint."""
    phi = abs(float(info.get('disturbance_amplitude_v', 0.0)))
    kb = info.get('kb_v_s_per_rad', {})
    return {
        j: (float(u) + phi) / float(kb[j]) for j, u in info.get('u_max_v', {}).items() if j in kb
    }


def controller_of(info: dict[str, Any]) -> str:
    """The run's law: one name, or ``joint=name`` pairs when the joints differ."""
    per = info.get('controller') or {}
    names = sorted(set(per.values()))
    if not names:
        return ControllerNodeParams.controller  # the run did not say: the default law
    if len(names) == 1:
        return names[0]
    return ', '.join(f'{j}={c}' for j, c in per.items())
