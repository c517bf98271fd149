"""The paper's claims (SPEC §6), checked against measured metrics: holds / does not hold."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: "Roughly the same": relative RMS-error difference allowed for Sim 4 vs Sim 1.
ROUGHLY_SAME_REL = 0.25
#: "Reduce the error markedly": Sim 3 RMS error at most this fraction of Sim 1's.
MARKEDLY_FRACTION = 0.5
#: Set-point error "→ 0": final |e| below this [rad].
SETPOINT_FINAL_RAD = 1e-3
#: "No chattering": chattering index below this [steps/s].
NO_CHATTER_PER_S = 1.0
#: What a table shows for a claim or metric whose window the run is too short for.
NOT_JUDGED = 'not judged'


@dataclass(frozen=True)
class Claim:
    """One checked claim."""

    claim: str
    scenario: str
    holds: bool | None
    measured: str

    def __post_init__(self) -> None:
        # A claim whose measured figures are missing (NaN: a run too short for its window,
        # e.g. "t ≥ 5 s" needs 6 s; _fmt writes them NOT_JUDGED) is not judged rather than
        # failed or passed.
        if NOT_JUDGED in self.measured or 'nan' in self.measured:
            object.__setattr__(self, 'holds', None)

    @property
    def verdict(self) -> str:
        """'holds', 'does not hold' or 'not judged'."""
        return {True: 'holds', False: 'does not hold', None: 'not judged'}[self.holds]


def _j(m: dict[str, Any], key: str) -> dict[str, float]:
    return {j: v[key] for j, v in m['joints'].items()}


def _fmt(d: dict[str, float], unit: str = 'rad', prec: str = '.4g') -> str:
    return ', '.join(
        f'{j} {v:{prec}} {unit}' if v == v else f'{j} {NOT_JUDGED}' for j, v in d.items()
    )


def check_claims(
    runs: dict[str, dict[str, Any]], sweep: dict[float, dict[str, Any]] | None = None
) -> list[Claim]:
    """Check SPEC §6 on the metrics of the runs at hand.

    Parameters
    ----------
    runs : dict
        Scenario id (``sim1`` …) -> metrics dict (as in ``metrics.json``, plus
        ``'bound_motor_velocity'`` per joint when known).
    sweep : dict, optional
        Control period ε [s] -> metrics of the Sim 2 runs.
    """
    claims: list[Claim] = []
    for sid, m in sorted(runs.items()):
        vmax = _j(m, 'max_abs_motor_velocity_rad_per_s')
        bound = m.get('motor_velocity_bound_rad_per_s', {})
        claims.append(
            Claim(
                '(a) all signals bounded (every recorded value finite, plant '
                'within its divergence bounds)',
                sid,
                bool(m['all_finite']),
                'max |θ̇m|: '
                + _fmt(vmax, 'rad/s', '.1f')
                + '; max |Ia|: '
                + _fmt(_j(m, 'max_abs_current_a'), 'A', '.1f'),
            )
        )
        if bound:
            claims.append(
                Claim(
                    '(a) eq. (30): |θ̇m| ≤ (u_max + φmax)/kb',
                    sid,
                    all(vmax[j] <= bound.get(j, float('inf')) for j in vmax),
                    'max |θ̇m|: '
                    + _fmt(vmax, 'rad/s', '.1f')
                    + f'; bound {next(iter(bound.values())):.1f} rad/s',
                )
            )
        vm = _j(m, 'max_abs_voltage_v')
        ch = _j(m, 'chattering_steps_per_s')
        sat = _j(m, 'saturated_fraction')
        u_max = m.get('u_max_v') or {}
        claims.append(
            Claim(
                '(d) voltages within ±u_max',
                sid,
                all(vm[j] <= u_max[j] for j in vm) if set(vm) <= set(u_max) else None,
                'max |v|: '
                + _fmt(vm, 'V', '.2f')
                + '; saturated: '
                + _fmt({j: 100 * s for j, s in sat.items()}, '%', '.2f'),
            )
        )
        claims.append(
            Claim(
                f'(d) no chattering (< {NO_CHATTER_PER_S:g} jumps > 2 V per s, t ≥ 1 s)',
                sid,
                all(c < NO_CHATTER_PER_S for c in ch.values()),
                _fmt(ch, '/s', '.2f'),
            )
        )
        if sid == 'sim5':
            fin = _j(m, 'final_abs_error_rad')
            claims.append(
                Claim(
                    f'(b) set-point error → 0 (final |e| < {SETPOINT_FINAL_RAD:g} rad)',
                    sid,
                    all(v < SETPOINT_FINAL_RAD for v in fin.values()),
                    'final |e|: ' + _fmt(fin, 'rad', '.3g'),
                )
            )
        else:
            mx = _j(m, 'max_abs_error_rad')
            late = _j(m, 'max_abs_error_after_5s_rad')
            claims.append(
                Claim(
                    '(b) tracking error of limited precision, reducing after the '
                    'start (max |e|, t ≥ 5 s < max |e| overall)',
                    sid,
                    all(late[j] < mx[j] for j in mx),
                    'max |e| overall: ' + _fmt(mx) + '; t ≥ 5 s: ' + _fmt(late),
                )
            )
        if sid in ('sim1', 'sim4', 'sim6', 'sim3'):
            ini = _j(m, 'initial_max_abs_error_rad')
            names = list(ini)
            claims.append(
                Claim(
                    'initial error least in joint 1, most in joint 3 (t < 1 s)',
                    sid,
                    ini[names[0]] == min(ini.values()) and ini[names[-1]] == max(ini.values()),
                    _fmt(ini),
                )
            )
    s1 = runs.get('sim1')
    if s1 is not None and 'sim3' in runs:
        r1, r3 = _j(s1, 'rms_error_rad'), _j(runs['sim3'], 'rms_error_rad')
        claims.append(
            Claim(
                f'Sim 3: higher gains reduce the error markedly (RMS ≤ '
                f'{MARKEDLY_FRACTION:g} × Sim 1)',
                'sim3',
                all(r3[j] <= MARKEDLY_FRACTION * r1[j] for j in r1),
                'RMS e sim3/sim1: ' + ', '.join(f'{j} {r3[j] / r1[j]:.3f}' for j in r1),
            )
        )
    if s1 is not None and 'sim4' in runs:
        r1, r4 = _j(s1, 'rms_error_rad'), _j(runs['sim4'], 'rms_error_rad')
        claims.append(
            Claim(
                f'Sim 4: k̂b = 0.8 kb behaves roughly like 0.95 kb (RMS within '
                f'±{100 * ROUGHLY_SAME_REL:g} %)',
                'sim4',
                all(abs(r4[j] / r1[j] - 1) <= ROUGHLY_SAME_REL for j in r1),
                'RMS e sim4/sim1: ' + ', '.join(f'{j} {r4[j] / r1[j]:.3f}' for j in r1),
            )
        )
    if s1 is not None and 'sim6' in runs:
        m1, m6 = _j(s1, 'max_abs_error_rad'), _j(runs['sim6'], 'max_abs_error_rad')
        j1 = next(iter(m1))
        claims.append(
            Claim(
                'Sim 6: larger error than Sim 1 (paper: joint-1 max 0.077 vs 0.045 rad)',
                'sim6',
                all(m6[j] > m1[j] for j in m1),
                f'{j1} max |e|: sim6 {m6[j1]:.4f} vs sim1 {m1[j1]:.4f} rad; all: ' + _fmt(m6),
            )
        )
    if sweep and len(sweep) > 1:
        eps_sorted = sorted(sweep, reverse=True)
        joints = list(next(iter(sweep.values()))['joints'])
        joint = joints[min(1, len(joints) - 1)]
        err = [sweep[e]['joints'][joint]['max_abs_error_rad'] for e in eps_sorted]
        claims.append(
            Claim(
                f'(e) smaller ε gives smaller {joint} error (max |e| over ε = '
                + ', '.join(f'{e:g}' for e in eps_sorted)
                + ' s)',
                'sim2',
                all(b <= a for a, b in zip(err, err[1:])),
                ', '.join(f'{e:g} s: {x:.4g} rad' for e, x in zip(eps_sorted, err)),
            )
        )
        if 0.001 in sweep and 0.0005 in sweep:
            a, b = (
                sweep[0.001]['joints'][joint]['max_abs_error_rad'],
                sweep[0.0005]['joints'][joint]['max_abs_error_rad'],
            )
            claims.append(
                Claim(
                    '(e) paper: no difference between ε = 1 ms and 0.5 ms (within 5 %)',
                    'sim2',
                    abs(b / a - 1) <= 0.05,
                    f'{joint} max |e|: {a:.4g} vs {b:.4g} rad ({100 * (b / a - 1):+.1f} %)',
                )
            )
    return claims
