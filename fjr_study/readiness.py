"""``fjr ready``: whether the voltage law tracks without chattering on a robot's sensors.

Given the facts of a robot (encoder counts per revolution, angle noise σ, velocities measured or
by differences, sample-to-command latency and its jitter, the control period), one short study
of offline runs answers (docs/hardware_law.md):

1. a reference: the scenario with ideal sensors, no latency and the paper's law;
2. the candidates on the facts: the paper's law, and the law with its hardware settings (the
   scenario's own, else suggested: the joint observer with K̂/M̂ from the robot, the θmd
   filter of 10 ms);
3. the margin: the hardware candidate on harsher facts (``edge``: a 4× coarser encoder,
   twice the noise, half a period more latency) and with its filter τ halved and doubled
   (``tuning``);
4. only when that gives no ready answer: the hardware candidate with a shorter TDE filter τd
   (``hw.tde_filter_s``; :data:`TDE_LADDER_PERIODS`: ε/2, ε/4 and 0, those below its own τd),
   each with its own harsher facts when it passes at the facts: τd's lag adds to the latency
   in the time-delay estimate's loop, so a robot with measured velocities and a latency near
   one period can need a τd the scenario's stability-map choice does not give;
5. only when still no candidate passes: each fact improved on its own (4× the counts, a
   quarter of the noise, velocities measured, no latency, half the period), to say which one
   to change.

A run passes when its worst joint chatters at most ``max_chatter`` jumps/s, saturates at most
``max_saturation`` of the steps and its max |e| is at most ``max_error_ratio`` × the
reference's. The answer is yes (exit 0) when a candidate passes on the facts and, for the
hardware settings (any τd), passes at least one of its own harsher facts too (a candidate that
passes only exactly at the facts is at the edge: short runs miss the sporadic chatter a 20-s
run shows there); else no
(exit 1). A no at the edge is a safety margin, and its verdict says so: the figure at the
facts, the closest harsher fact and the reason (:meth:`Verdict.no_margin`).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field, replace
import itertools
import json
import math
from pathlib import Path
import time
from typing import TYPE_CHECKING, Any, Sequence

from fjr_msgs_py.errors import FjrError

if TYPE_CHECKING:  # NumPy and the scenarios when the study runs, not for every `fjr --help`
    import numpy as np

    from fjr_sim.scenario import Scenario

#: The θmd filter τ [s] and observer bandwidth ω_o [rad/s] suggested when a scenario has none
#: (sim1_hardware's; docs/hardware_law.md: τ = 20 ms is unstable, 5 ms chatters at 1 ms).
SUGGESTED_TAU_S = 0.01
SUGGESTED_OBSERVER_RAD_PER_S = 5.0
#: The time-delay estimate's filter τd [s] suggested with them (sim1_hardware's: latency beyond
#: one period and the stability map of docs/hardware_law.md), and gap-aware steps on.
SUGGESTED_TDE_S = 0.003
#: The TDE filter's τd tried after the hardware settings' own gave no ready answer, in control
#: periods, largest first (only those below the settings' τd): the filter's pole
#: α = e^(−ε/τd) is e^(−2) at ε/2, e^(−4) < 2 % at ε/4 (the filter nearly off) and 0 at 0 (off:
#: the paper's estimate), so the ladder spans the filter from half on to off in the units the
#: law's difference quotients and the latency are counted in. Its lag adds to the latency
#: in the time-delay estimate's loop (docs/hardware_law.md, case D).
TDE_LADDER_PERIODS = (0.5, 0.25, 0.0)
#: Configurations sampled for the range of each joint's link inertia.
INERTIA_SAMPLES = 400


@dataclass(frozen=True)
class Facts:
    """A robot's sensor and timing facts.

    Attributes
    ----------
    counts : int
        Encoder counts per revolution on θ and θm (0: exact).
    noise_rad : float
        σ of the angle noise [rad].
    velocity : str
        ``measured`` or ``difference``.
    latency_s, jitter_s : float
        Sample-to-command latency [s] and its jitter (uniform in [0, jitter)) [s].
    period_s : float or None
        Control period ε [s]; None: the scenario's.
    """

    counts: int = 0
    noise_rad: float = 0.0
    velocity: str = 'measured'
    latency_s: float = 0.0
    jitter_s: float = 0.0
    period_s: float | None = None

    def sets(self) -> list[str]:
        """The ``--set`` overrides of the sensors and the period."""
        out = [
            f'sensor.encoder_counts_per_rev={self.counts}',
            f'sensor.noise_rad={self.noise_rad}',
            f'sensor.velocity={self.velocity}',
        ]
        if self.period_s is not None:
            out.append(f'control_period_s={self.period_s}')
        return out

    def describe(self) -> str:
        """One line of the facts."""
        period = '' if self.period_s is None else f', ε {self.period_s * 1e3:g} ms'
        return (
            f'{self.counts or "exact"} counts/rev, σ {self.noise_rad:g} rad, velocity '
            f'{self.velocity}, latency {self.latency_s * 1e3:g} ms + jitter '
            f'{self.jitter_s * 1e3:g} ms{period}'
        )


@dataclass(frozen=True)
class Case:
    """One run of the study.

    A role (``reference``, ``candidate``, ``edge``, ``tuning``, ``fix``), a name, the facts,
    the law's settings (``--set`` overrides) and, for an edge or tuning case, the name of the
    candidate whose margin it tests.
    """

    role: str
    name: str
    facts: Facts
    settings: tuple[str, ...] = ()
    of: str = ''


@dataclass
class Outcome:
    """A case's worst-joint figures (NaN when the run failed) and whether it passed."""

    case: Case
    max_error_rad: float = math.nan
    chatter_per_s: float = math.nan
    saturated: float = math.nan
    error: str = ''
    passed: bool = False
    error_ratio: float = math.nan


@dataclass(frozen=True)
class Criteria:
    """What passing means (module docstring)."""

    max_chatter: float = 1.0
    max_saturation: float = 0.05
    max_error_ratio: float = 1.25


def inertia_range(scenario: Scenario, samples: int = INERTIA_SAMPLES) -> np.ndarray:
    """The smallest and largest D_ii [kg m²] of each joint over the reference's range, (2, n).

    Each joint's angle is drawn uniformly between the smallest and largest value of its θd
    over the run (seeded), plus θ = 0 and the range's corners.
    """
    import numpy as np

    from fjr_controller.trajectory import window_points
    from fjr_robot.dynamics import mass_matrix

    plant = scenario.plant_params()
    eps = scenario.control_period
    steps = max(2, round(scenario.duration / eps))
    thd, _ = window_points(scenario.trajectory_params(), 0, min(steps, 200_000), eps)
    lo, hi = thd.min(axis=0), thd.max(axis=0)
    rng = np.random.default_rng(0)
    qs = [np.zeros(plant.n), lo, hi, *rng.uniform(lo, hi, size=(samples, plant.n))]
    if plant.n <= 4:
        qs.extend(np.array(c) for c in itertools.product(*zip(lo, hi)))
    d = np.array([np.diag(mass_matrix(plant.arm, q)) for q in qs])
    return np.stack([d.min(axis=0), d.max(axis=0)])


def spring_rates(scenario: Scenario) -> np.ndarray:
    """The suggested K̂/M̂ [1/s²] of each joint: K over √(min D_ii · max D_ii).

    The geometric mean of the inertia range: the model's error is at most √(max/min) either
    way. K over the smallest inertia (the largest K/M) chatters from two periods of latency on
    Sim 1's joint 1, whose D_11 spans 0.067–2.2 kg m²; far below the range (300 1/s² there) the
    observer is unstable (docs/hardware_law.md, "Choosing K̂/M̂").
    """
    import numpy as np

    d = inertia_range(scenario)
    k = np.asarray(scenario.plant_params().motor.k, dtype=float)
    return k / np.sqrt(d[0] * d[1])


def hardware_settings(scenario: Scenario) -> tuple[str, ...]:
    """The hardware settings of every joint as ``--set`` overrides.

    None (``()``) when the scenario sets an observer on every joint (its own settings are
    used); else suggested: K̂/M̂ from :func:`spring_rates`, r̂ = the gear, τ, τd and ω_o as
    suggested.
    """
    names = scenario.joint_names
    if all(scenario.law_params(j).observer_bandwidth > 0 for j in names):
        return ()
    m = scenario.plant_params().motor
    rates = spring_rates(scenario)
    out = []
    for i, j in enumerate(names):
        node = f'{j}_controller'
        out += [
            f'{node}:hw.observer_bandwidth_rad_per_s={SUGGESTED_OBSERVER_RAD_PER_S}',
            f'{node}:hw.observer_spring_rate_per_s2={float(rates[i]):.6g}',
            f'{node}:hw.observer_gear_ratio={float(m.r[i])}',
            f'{node}:hw.md_filter_s={SUGGESTED_TAU_S}',
            f'{node}:hw.md_filter_order=1',
            f'{node}:hw.tde_filter_s={SUGGESTED_TDE_S}',
            f'{node}:hw.gap_aware=true',
            f'{node}:hw.received_voltage=held',
        ]
    return tuple(out)


PAPER = (
    'hw.observer_bandwidth_rad_per_s=0',
    'hw.md_filter_s=0',
    'hw.latency_s=0',
    'hw.tde_filter_s=0',
    'hw.gap_aware=false',
    'hw.received_voltage=paper',
)


def _tau(scenario: Scenario, settings: Sequence[str]) -> float:
    sc = scenario.with_sets(settings)
    return max(sc.law_params(j).md_filter_tau for j in sc.joint_names) or SUGGESTED_TAU_S


#: The hardware candidate's name (its edge and tuning cases say ``of`` it).
HARDWARE = 'hardware settings'


def edges(candidate: Case, eps: float) -> list[Case]:
    """The harsher facts of ``candidate``: its margin.

    A 4× coarser encoder (2^20 counts for exact angles), twice the noise (at least 5e-5 rad),
    half a period more latency; named after what the candidate's name adds to the hardware
    candidate's (``τd = 0 ms: …``).
    """
    f, hw, name = candidate.facts, candidate.settings, candidate.name
    extra = name.removeprefix(HARDWARE).lstrip(', ')
    prefix = f'{extra}: ' if extra else ''
    coarser = max(1, f.counts // 4) if f.counts else 1 << 20
    return [
        Case('edge', f'{prefix}encoder {coarser} counts', replace(f, counts=coarser), hw, name),
        Case(
            'edge',
            f'{prefix}noise × 2',
            replace(f, noise_rad=max(2 * f.noise_rad, 5e-5)),
            hw,
            name,
        ),
        Case(
            'edge', f'{prefix}latency + ε/2', replace(f, latency_s=f.latency_s + eps / 2), hw, name
        ),
    ]


def tde_ladder(scenario: Scenario, hardware: Case, eps: float) -> list[Case]:
    """The ``hardware`` candidate with each shorter τd: :data:`TDE_LADDER_PERIODS` × ``eps``.

    ``eps`` is the control period [s]; only the τd below the candidate's own, largest first.
    """
    hw = hardware.settings
    sc = scenario.with_sets(hw)
    own = max(sc.law_params(j).tde_filter_tau for j in sc.joint_names)
    taus = sorted({round(k * eps, 12) for k in TDE_LADDER_PERIODS if k * eps < own}, reverse=True)
    return [
        Case(
            'candidate',
            f'{hardware.name}, τd = {t * 1e3:g} ms',
            hardware.facts,
            (*hw, f'hw.tde_filter_s={t}'),
        )
        for t in taus
    ]


def plan(scenario: Scenario, facts: Facts) -> tuple[list[Case], list[Case]]:
    """``(study, fixes)``: the reference, candidates and edge cases; the one-fact fixes."""
    hw = hardware_settings(scenario)
    eps = facts.period_s or scenario.control_period
    tau = _tau(scenario, hw)
    study = [
        Case(
            'reference',
            "ideal sensors, no latency, paper's law",
            Facts(period_s=facts.period_s),
            PAPER,
        ),
        Case('candidate', "paper's law", facts, PAPER),
        Case('candidate', HARDWARE, facts, hw),
    ]
    study += [
        *edges(study[-1], eps),
        *(
            Case('tuning', f'τ = {t * 1e3:g} ms', facts, (*hw, f'hw.md_filter_s={t}'), HARDWARE)
            for t in (tau / 2, tau * 2)
        ),
    ]
    fixes = []
    if facts.counts and facts.counts < 1 << 20:
        fixes.append(
            (
                'encoder counts',
                f'{min(4 * facts.counts, 1 << 20)} counts/rev',
                replace(facts, counts=min(4 * facts.counts, 1 << 20)),
            )
        )
    if facts.noise_rad:
        fixes.append(
            (
                'angle noise',
                f'σ {facts.noise_rad / 4:g} rad',
                replace(facts, noise_rad=facts.noise_rad / 4),
            )
        )
    if facts.velocity == 'difference':
        fixes.append(
            ('velocity source', 'velocities measured', replace(facts, velocity='measured'))
        )
    if facts.latency_s or facts.jitter_s:
        fixes.append(
            ('latency', 'no latency, no jitter', replace(facts, latency_s=0.0, jitter_s=0.0))
        )
    fixes.append(('control period', f'ε {eps / 2 * 1e3:g} ms', replace(facts, period_s=eps / 2)))
    return study, [Case('fix', f'{what}: {how}', f, hw) for what, how, f in fixes]


def run_case(job: tuple[str, str | None, tuple[str, ...], Case, float, str]) -> Outcome:
    """One case, offline, no bag (a worker process's job).

    ``job``: scenario id or file, robot file or None, the ``--set`` overrides, the case, the
    simulated seconds, the run's directory.
    """
    from fjr_sim.latency import LatencyModel
    from fjr_sim.scenario import load_scenario
    from fjr_sim.simulate import simulate

    scenario_id, robot, sets, case, duration, out = job
    f = case.facts
    sc = load_scenario(scenario_id, [*sets, *f.sets(), *case.settings], robot)
    lat = (
        LatencyModel(latency_s=f.latency_s, jitter_s=f.jitter_s)
        if f.latency_s or f.jitter_s
        else None
    )
    res = Outcome(case)
    try:
        m = simulate(sc, Path(out), duration, latency=lat, bag=False).metrics
    except Exception as exc:  # noqa: BLE001 - a diverged run is a failed case, not a crash
        res.error = f'{type(exc).__name__}: {exc}'
        return res
    js = m['joints'].values()
    res.max_error_rad = max(j['max_abs_error_rad'] for j in js)
    res.chatter_per_s = max(j['chattering_steps_per_s'] for j in js)
    res.saturated = max(j['saturated_fraction'] for j in js)
    return res


def describe_settings(scenario: Scenario, case: Case) -> str:
    """The law's hardware settings in a case, per joint, as ``--set`` text."""
    sc = scenario.with_sets(case.settings)
    parts = []
    for j in sc.joint_names:
        p = sc.law_params(j)
        if p.paper:
            parts.append(f"{j}: the paper's law")
            continue
        parts.append(
            f'{j}: hw.observer_bandwidth_rad_per_s={p.observer_bandwidth:g}, '
            f'hw.observer_spring_rate_per_s2={p.spring_rate:g}, '
            f'hw.observer_gear_ratio={p.gear_ratio:g}, hw.md_filter_s={p.md_filter_tau:g}'
            f', hw.md_filter_order={p.md_filter_order}, hw.latency_s={p.latency:g}'
            f', hw.tde_filter_s={p.tde_filter_tau:g}, '
            f'hw.gap_aware={str(p.gap_aware).lower()}, '
            f'hw.received_voltage={p.received_voltage}'
        )
    return '; '.join(parts)


def judge(outcomes: list[Outcome], ref: float, c: Criteria) -> None:
    """Each outcome's error ratio to the reference's max |e| ``ref`` [rad]; whether it passes."""
    for o in outcomes:
        o.error_ratio = o.max_error_rad / ref if ref > 0 else math.nan
        o.passed = (
            not o.error
            and o.chatter_per_s <= c.max_chatter
            and o.saturated <= c.max_saturation
            and o.error_ratio <= c.max_error_ratio
        )


#: Why the check requires a harsher fact to pass too (the verdict states it).
MARGIN_REASON = (
    'facts are estimates, and a short run passing with nothing to spare has '
    'chattered over 20 s: 4 096 counts with 1 ms, without the TDE filter, 0.7 then '
    '10.1 jumps/s'
)


@dataclass
class Verdict:
    """The answer: ``ready``, the settings that pass, every outcome, the fix (if any)."""

    ready: bool
    facts: Facts
    settings: str
    outcomes: list[Outcome] = field(default_factory=list)
    fixes: list[str] = field(default_factory=list)
    nearest: str = ''
    edge: bool = False
    #: The chosen candidate's name ('' when not ready).
    chosen: str = ''

    def table(self) -> str:
        """Every case as a Markdown table."""
        lines = [
            '| role | case | max \\|e\\| [rad] | × reference | chatter [1/s] | '
            'saturated [%] | pass |',
            '|---|---|---|---|---|---|---|',
        ]
        for o in self.outcomes:
            fig = (
                f'{o.max_error_rad:.4f} | {o.error_ratio:.2f} | {o.chatter_per_s:.1f} | '
                f'{100 * o.saturated:.1f}'
                if not o.error
                else f'failed: {o.error[:60]} | | |'
            )
            lines.append(
                f'| {o.case.role} | {o.case.name} | {fig} | {"yes" if o.passed else "no"} |'
            )
        return '\n'.join(lines)

    def summary(self) -> str:
        """The answer in words."""
        if self.ready:
            edge = self._margin_cases(self.chosen) or self._margin_cases(HARDWARE)
            held = sum(o.passed for o in edge)
            return (
                f'READY: the law tracks without chattering on {self.facts.describe()} '
                f'with the {self.settings}; margin: {held} of {len(edge)} harsher facts '
                'and filter settings still pass (table).'
            )
        fix = (
            ('; it would with ' + ' or '.join(self.fixes))
            if self.fixes
            else (
                '; no single fact changed makes it pass (closest: '
                + self.nearest
                + '; change it and run again)'
            )
        )
        why = self.no_margin() if self.edge else 'no setting tracks without chattering'
        return f'NOT READY: {why} on {self.facts.describe()}{fix}.'

    def _margin_cases(self, candidate: str) -> list[Outcome]:
        """The edge and tuning outcomes of ``candidate``."""
        return [
            o
            for o in self.outcomes
            if o.case.role in ('edge', 'tuning') and o.case.of == candidate
        ]

    def no_margin(self) -> str:
        """Why a pass exactly at the facts is a no: the safety margin, stated with its figures.

        The check asks for one harsher fact to pass too (:data:`MARGIN_REASON`): a robot's
        facts are estimates, and a pass with nothing to spare has been followed by chatter
        over a full run. A full run at exactly these facts may still pass narrowly.
        """
        hw = next((o for o in self.outcomes if o.case.role == 'candidate' and o.passed), None)
        name = hw.case.name if hw is not None else HARDWARE
        edge = [o for o in self._margin_cases(name) if o.case.role == 'edge' and not o.error]
        near = min(edge, key=lambda o: o.chatter_per_s) if edge else None
        at = f' ({hw.chatter_per_s:.1f} jumps/s)' if hw is not None else ''
        closest = (
            f'; closest harsher fact: {near.case.name}, {near.chatter_per_s:.1f} jumps/s'
            if near is not None
            else ''
        )
        return (
            f'safety margin: the {name} pass at the facts{at} but no harsher fact passes'
            f'{closest}; a full run at exactly these facts may pass narrowly, and the check '
            f'says no without margin ({MARGIN_REASON})'
        )


def study_duration(scenario: Scenario) -> float:
    """The runs' length [s] when not given.

    1.5 s past the reference's first velocity reversal (t = π/ω, where the encoder stops
    dithering and chatter shows first), at least 4 s, at most the scenario's duration.
    """
    w = scenario.trajectory_params().omega
    reversal = math.pi / w if w > 0 else 0.0
    return min(scenario.duration, max(4.0, reversal + 1.5))


def study(
    scenario_id: str,
    facts: Facts,
    *,
    robot: str | None = None,
    sets: Sequence[str] = (),
    duration: float | None = None,
    workers: int = 2,
    criteria: Criteria = Criteria(),
    out: Path,
) -> Verdict:
    """Run the study (module docstring) into ``out``; the verdict.

    Raises
    ------
    FjrError
        When the reference run itself fails.
    """
    from fjr_sim.scenario import load_scenario

    scenario = load_scenario(scenario_id, sets, robot)
    if duration is None:
        duration = study_duration(scenario)
    cases, fixes = plan(scenario, facts)
    out.mkdir(parents=True, exist_ok=True)

    def run(batch: list[Case], first: int) -> list[Outcome]:
        from concurrent.futures import ProcessPoolExecutor  # not for every command's parser

        jobs = [
            (scenario_id, robot, tuple(sets), c, duration, str(out / 'runs' / f'c{i:02d}'))
            for i, c in enumerate(batch, first)
        ]
        with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
            return list(pool.map(run_case, jobs))

    outcomes = run(cases, 0)
    ref = outcomes[0]
    if ref.error:
        raise FjrError(f'the reference run failed: {ref.error}')

    def more(batch: list[Case]) -> list[Outcome]:
        got = run(batch, len(outcomes)) if batch else []
        judge(got, ref.max_error_rad, criteria)
        return got

    judge(outcomes, ref.max_error_rad, criteria)
    v = verdict_of(scenario, facts, outcomes)
    if not v.ready:  # a shorter τd, each passing one with its own margin
        eps = facts.period_s or scenario.control_period
        ladder = more(tde_ladder(scenario, next(c for c in cases if c.name == HARDWARE), eps))
        outcomes += ladder
        outcomes += more([e for o in ladder if o.passed for e in edges(o.case, eps)])
        v = verdict_of(scenario, facts, outcomes)
    if not v.ready:
        extra = more(fixes)
        v.outcomes += extra
        v.fixes = [o.case.name for o in extra if o.passed]
        done = [o for o in extra if not o.error]
        if done:
            near = min(done, key=lambda o: (o.chatter_per_s, o.error_ratio))
            v.nearest = f'{near.case.name}, {near.chatter_per_s:.1f} jumps/s'
    return v


def verdict_of(scenario: Scenario, facts: Facts, outcomes: list[Outcome]) -> Verdict:
    """The best candidate that passes with its margin (the paper's law needs none), if any."""

    def margin(o: Outcome) -> bool:
        return o.case.name == "paper's law" or any(
            e.passed for e in outcomes if e.case.role == 'edge' and e.case.of == o.case.name
        )

    cands = [o for o in outcomes if o.case.role == 'candidate' and o.passed]
    passing = [o for o in cands if margin(o)]
    best = min(passing, key=lambda o: o.max_error_rad) if passing else None
    return Verdict(
        ready=best is not None,
        facts=facts,
        settings=(f'{best.case.name} ({describe_settings(scenario, best.case)})' if best else ''),
        outcomes=outcomes,
        edge=best is None and bool(cands),
        chosen=best.case.name if best else '',
    )


def figure(v: Verdict, path: Path, criteria: Criteria) -> Path:
    """Chatter and max |e| / reference of every case, with the pass limits (PNG)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    names = [f'{o.case.role}: {o.case.name}' for o in v.outcomes]
    y = np.arange(len(names))
    colors = ['tab:green' if o.passed else 'tab:red' for o in v.outcomes]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 0.45 * len(names) + 1.5), sharey=True)
    chatter = [o.chatter_per_s if not o.error else 0.0 for o in v.outcomes]
    a.barh(y, np.maximum(chatter, 1e-2), color=colors)
    a.set_xscale('log')
    a.axvline(criteria.max_chatter, color='k', ls='--')
    a.set_xlabel('chatter [jumps > 2 V per s] (log; limit dashed)')
    cap = 3.0 * criteria.max_error_ratio
    b.barh(y, [min(o.error_ratio, cap) if not o.error else cap for o in v.outcomes], color=colors)
    b.axvline(criteria.max_error_ratio, color='k', ls='--')
    b.set_xlim(0.0, cap)
    b.set_xlabel(f'max |e| / reference (limit dashed; clipped at {cap:g})')
    a.set_yticks(y, names)
    a.invert_yaxis()
    fig.suptitle(('READY' if v.ready else 'NOT READY') + ': ' + v.facts.describe(), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def cmd_ready(args: argparse.Namespace) -> int:
    """Whether the voltage law tracks without chattering on a robot's sensors and timing.

    Runs a short offline study around the facts (fjr_study/readiness.py): a reference with
    ideal sensors, the paper's law and the hardware settings on the facts, harsher facts for
    the margin, and — when the answer is no — the hardware settings with a shorter TDE filter
    τd (ε/2, ε/4, 0; each with its own margin), then, if still no, each fact improved alone.
    Prints the table and the verdict, writes ready.md, ready.json and ready.png to --out.
    Exit 0: ready; 1: not.
    """
    bad = [
        f'--{n} must be >= 0'
        for n, x in (
            ('counts', args.counts),
            ('noise', args.noise),
            ('latency', args.latency),
            ('jitter', args.jitter),
        )
        if not x >= 0
    ]
    if args.period is not None and not args.period > 0:
        bad.append('--period must be > 0')
    if bad:
        raise FjrError('; '.join(bad))
    facts = Facts(
        counts=args.counts,
        noise_rad=args.noise,
        velocity=args.velocity,
        latency_s=args.latency / 1e3,
        jitter_s=args.jitter / 1e3,
        period_s=None if args.period is None else args.period / 1e3,
    )
    crit = Criteria(
        max_chatter=args.max_chatter,
        max_error_ratio=args.max_error_ratio,
        max_saturation=args.max_saturation,
    )
    out = Path(args.out or f'runs/ready-{time.strftime("%Y%m%d-%H%M%S")}')
    v = study(
        args.scenario,
        facts,
        robot=args.robot,
        sets=args.set,
        duration=args.duration,
        workers=args.workers,
        criteria=crit,
        out=out,
    )
    text = f'{v.table()}\n\n{v.summary()}\n'
    (out / 'ready.md').write_text(text)
    (out / 'ready.json').write_text(
        json.dumps(
            {
                'ready': v.ready,
                'chosen': v.chosen,
                'summary': v.summary(),
                'facts': asdict(facts),
                'criteria': asdict(crit),
                'fixes': v.fixes,
                'cases': [
                    {
                        'role': o.case.role,
                        'name': o.case.name,
                        'settings': o.case.settings,
                        'margin_of': o.case.of,
                        'facts': asdict(o.case.facts),
                        'max_abs_error_rad': o.max_error_rad,
                        'error_ratio': o.error_ratio,
                        'chattering_steps_per_s': o.chatter_per_s,
                        'saturated_fraction': o.saturated,
                        'error': o.error,
                        'passed': o.passed,
                    }
                    for o in v.outcomes
                ],
            },
            indent=2,
        )
    )
    figure(v, out / 'ready.png', crit)
    print(text + f'written: {out / "ready.md"}, ready.json, ready.png')
    return 0 if v.ready else 1


def add_ready_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``ready`` to ``sub`` (what ``add_subparsers`` returned); return it."""
    p = sub.add_parser(
        'ready',
        help='will the law track without chatter on these sensors and '
        'this timing? (a short study; exit 0 = yes)',
        description=cmd_ready.__doc__,
    )
    p.add_argument(
        '--scenario',
        default='sim1_hardware',
        help='scenario id or params file to study (default sim1_hardware)',
    )
    p.add_argument('--robot', default=None, metavar='FILE', help='robot params file or URDF')
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='[NODE:]NAME=VALUE',
        help='override a scenario parameter (repeatable)',
    )
    p.add_argument(
        '--counts',
        type=int,
        required=True,
        metavar='N',
        help='encoder counts per revolution on θ and θm (0: exact)',
    )
    p.add_argument('--noise', type=float, default=0.0, metavar='RAD', help='angle noise σ [rad]')
    p.add_argument(
        '--velocity',
        choices=('measured', 'difference'),
        default='difference',
        help='velocities measured, or by backward differences (default)',
    )
    p.add_argument(
        '--latency', type=float, default=0.0, metavar='MS', help='sample-to-command latency [ms]'
    )
    p.add_argument(
        '--jitter',
        type=float,
        default=0.0,
        metavar='MS',
        help='latency jitter, uniform in [0, MS) [ms]',
    )
    p.add_argument(
        '--period',
        type=float,
        default=None,
        metavar='MS',
        help="control period ε [ms] (default: the scenario's)",
    )
    p.add_argument(
        '--duration',
        type=float,
        default=None,
        metavar='S',
        help="simulated seconds per run (default: 1.5 s past the reference's "
        'first velocity reversal, at least 4; Sim 1: 6.5)',
    )
    p.add_argument('--workers', type=int, default=2, metavar='N', help='parallel runs')
    p.add_argument(
        '--max-chatter',
        type=float,
        default=1.0,
        metavar='PER_S',
        help='pass: at most this many jumps > 2 V per s (default 1)',
    )
    p.add_argument(
        '--max-error-ratio',
        type=float,
        default=1.25,
        metavar='X',
        help="pass: max |e| at most X × the reference's (default 1.25)",
    )
    p.add_argument(
        '--max-saturation',
        type=float,
        default=0.05,
        metavar='F',
        help='pass: at most this fraction of steps saturated (default 0.05)',
    )
    p.add_argument('--out', default=None, metavar='DIR', help='default runs/ready-<time>')
    p.set_defaults(func=cmd_ready)
    return p
