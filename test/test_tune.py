"""``fjr tune`` on Optuna: search bounds, storage, pruning, determinism, resume, Ctrl-C."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time

import optuna
import psutil
import pytest
from test_sweep import dask_cluster  # noqa: F401, F811 - the fixture: a scheduler, a worker

from fjr_bringup.cli import main
from fjr_msgs_py.errors import FjrError
from fjr_study.tune import Bound, parse_search, prune_threshold, search_space, storage_url, tune

FAST = dict(duration=0.5, report_every_s=0.1)
#: Generous bounds [s] for a command to react (the machine may be loaded).
EXIT_WITHIN_S = 60.0
EVENT_WITHIN_S = 240.0


def _history(out: Path) -> list[list[str]]:
    """history.csv without the wall-time column (what must repeat exactly)."""
    rows = list(csv.reader((out / 'history.csv').open()))
    wall = rows[0].index('wall_s')
    return [r[:wall] + r[wall + 1 :] for r in rows]


@pytest.mark.parametrize(
    'item,match',
    [
        ('kp', 'expected NAME=LO:HI'),
        ('kp=1', 'expected NAME=LO:HI'),
        ('kp=1:2:lin', 'expected NAME=LO:HI'),
        ('nonsense=1:2', 'no controller parameter'),
        ('mode=1:2', 'is a string'),
        ('kp=a:2', 'numbers'),
        ('kp=2:1', 'LO < HI'),
        ('kp=-1:2', 'outside the range of kp'),
        ('kp=0:10:log', 'LO > 0'),
        ('kp=1:inf', 'finite'),
    ],
)
def test_bad_search_items(item, match):
    with pytest.raises(FjrError, match=match):
        parse_search(item)


def test_prune_thresholds():
    assert prune_threshold('median', [3, 1, 2, 5]) is None  # fewer than 5 finished
    assert prune_threshold('median', [3, 1, 2, 5, 4]) == 3
    assert prune_threshold('median', [3, 1, 2, 5, 4, 6]) == 3.5
    assert prune_threshold('best', [3, 1, 2, 5, 4]) == 1
    assert prune_threshold('none', range(9)) is None


def test_search_bounds_are_any_controller_parameter():
    assert parse_search('u_max_v=10:40') == Bound('u_max_v', 10.0, 40.0)
    assert parse_search('ki=1:2000:log') == Bound('ki', 1.0, 2000.0, True)
    assert [b.name for b in search_space('voltage')] == ['kp', 'kd', 'ki', 'beta']
    with pytest.raises(FjrError, match='given twice'):
        search_space('voltage', ['kp=1:2', 'kp=3:4'])
    b = Bound('kp', 50.0, 3000.0)
    assert (b.on_bound(2993.0), b.on_bound(60.0), b.on_bound(1500.0)) == ('upper', 'lower', None)
    assert Bound('ki', 1.0, 1000.0, True).on_bound(1.05) == 'lower'  # 1 % of the log range
    assert storage_url('x.db', Path('d')) == f'sqlite:///{Path("x.db").resolve()}'
    assert storage_url('postgresql://h/db', Path('d')) == 'postgresql://h/db'


def test_trials_are_stored_queryable_pruned_and_independent_of_workers(tmp_path):
    kw = dict(trials=12, batch=4, seed=3, **FAST)
    one = tune('sim1', tmp_path / 'one', workers=1, **kw)
    two = tune('sim1', tmp_path / 'two', workers=2, **kw)
    assert _history(tmp_path / 'one') == _history(tmp_path / 'two')
    assert one['best'] == two['best'] and one['best_score'] == two['best_score']
    assert one['best_score'] < one['start_score']
    study = optuna.load_study(
        study_name='fjr-tune', storage=f'sqlite:///{tmp_path / "one" / "study.db"}'
    )
    trials = study.get_trials()
    assert len(trials) == 12
    first = min(trials, key=lambda t: (t.user_attrs['batch'], t.user_attrs['slot']))
    assert first.params == {'kp': 500.0, 'kd': 12.0, 'ki': 200.0, 'beta': 1.0}  # sim1's gains
    assert first.value == one['start_score']
    assert {
        'rms_error_rad',
        'max_abs_error_rad',
        'chattering_steps_per_s',
        'wall_s',
        'status',
    } <= set(first.user_attrs)
    assert sorted(first.intermediate_values) == [1, 2, 3, 4, 5]  # every 0.1 s (100 steps)
    assert study.best_trial.params == one['best']
    # the median pruner stops trials worse than the median so far, and says so
    pruned = [t for t in trials if t.state == optuna.trial.TrialState.PRUNED]
    assert pruned and all(t.user_attrs['status'] == 'pruned' for t in pruned)
    assert one['states']['pruned'] == len(pruned)
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    for t in complete:  # intermediate scores: lower bounds growing to the final score
        steps = [t.intermediate_values[k] for k in sorted(t.intermediate_values)]
        assert steps == sorted(steps) and steps[-1] <= t.value
    for t in pruned:  # stopped once it could no longer beat the median of earlier batches
        last = max(t.intermediate_values)
        assert t.user_attrs['score'] == t.intermediate_values[last]
        earlier = [c.value for c in complete if c.user_attrs['batch'] < t.user_attrs['batch']]
        assert t.user_attrs['score'] > prune_threshold('median', earlier)


def test_a_larger_budget_extends_the_tuning_as_if_run_at_once(tmp_path):
    kw = dict(batch=4, seed=1, workers=2, **FAST)
    tune('sim1', tmp_path / 'grow', trials=8, **kw)
    grown = tune('sim1', tmp_path / 'grow', trials=12, **kw)
    assert (grown['kept'], grown['ran_now']) == (8, 4)
    tune('sim1', tmp_path / 'once', trials=12, **kw)
    assert _history(tmp_path / 'grow') == _history(tmp_path / 'once')


def test_another_tuning_in_the_same_directory_is_refused(tmp_path):
    tune('sim1', tmp_path / 't', trials=2, workers=1, **FAST)
    with pytest.raises(FjrError, match='holds another tuning.*seed'):
        tune('sim1', tmp_path / 't', trials=2, workers=1, seed=5, **FAST)
    # --force starts afresh: the old storage goes with the directory
    assert (
        main(
            [
                'tune',
                'sim1',
                '--duration',
                '0.5',
                '--trials',
                '2',
                '--workers',
                '1',
                '--seed',
                '5',
                '--quiet',
                '--force',
                '--out',
                str(tmp_path / 't'),
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / 't' / 'tune.json').read_text())['kept'] == 0
    (tmp_path / 'other').mkdir()
    (tmp_path / 'other' / 'x').write_text('x')
    with pytest.raises(FjrError, match='holds no tuning'):
        tune('sim1', tmp_path / 'other', trials=2, workers=1, **FAST)


@pytest.mark.parametrize('sampler', ['de', 'cmaes', 'qmc', 'random'])
def test_every_sampler_tunes_and_de_replays_from_the_storage(tmp_path, sampler):
    trials = 16 if sampler == 'de' else 8  # DE: at least two generations of popsize x 4
    kw = dict(trials=trials, popsize=2, sampler=sampler, workers=2, **FAST)
    s = tune('sim1', tmp_path / 'a', **kw)
    assert s['trials'] == trials and s['best_score'] <= s['start_score']
    again = tune('sim1', tmp_path / 'a', **kw)  # all finished: nothing runs again
    assert again['ran_now'] == 0 and again['best'] == s['best']


def test_an_optimum_on_a_bound_is_reported(tmp_path, capsys):
    out = tmp_path / 't'
    assert (
        main(
            [
                'tune',
                'sim1',
                '--duration',
                '0.5',
                '--search',
                'kp=10:20',
                '--search',
                'u_max_v=20:24',
                '--trials',
                '4',
                '--workers',
                '1',
                '--quiet',
                '--out',
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert re.search(r'kp = [\d.]+ +<- at the upper bound of \[10, 20\]', text), text
    summary = json.loads((out / 'tune.json').read_text())
    assert summary['on_bound']['kp'] == 'upper'
    assert (out / 'convergence.png').stat().st_size > 1000  # drawn by fjr_report.tune_report
    assert summary['search'] == ['kp=10.0:20.0', 'u_max_v=20.0:24.0']


def test_latency_and_sets_reach_every_trial(tmp_path):
    s = tune(
        'sim1',
        tmp_path / 't',
        trials=2,
        workers=1,
        duration=0.1,
        sets=['sensor.encoder_counts_per_rev=4096'],
        latency={'latency_s': 5e-4, 'jitter_s': 2e-4, 'drop': 0.0, 'seed': 0},
    )
    assert s['latency']['latency_s'] == 5e-4 and s['states']['ok'] == 2
    plain = tune(
        'sim1',
        tmp_path / 'plain',
        trials=1,
        workers=1,
        duration=0.1,
        sets=['sensor.encoder_counts_per_rev=4096'],
    )
    assert plain['start_score'] != s['start_score']  # the latency changed the run


# -- Ctrl-C and kill -------------------------------------------------------------------------


class _Command:
    """``fjr ARGS`` as a subprocess in a session of its own; its stderr lines collected."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'fjr_bringup.cli', *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self.changed = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            with self.changed:
                self.lines.append(line)
                self.changed.notify_all()
        with self.changed:
            self.lines.append('<eof>')
            self.changed.notify_all()

    def wait_for(self, pattern: str, count: int) -> int:
        """Wait until a line matches ``pattern`` with group(1) >= count; that number."""
        deadline = time.monotonic() + EVENT_WITHIN_S
        with self.changed:
            while True:
                for line in self.lines:
                    m = re.search(pattern, line)
                    if m and int(m.group(1)) >= count:
                        return int(m.group(1))
                assert '<eof>' not in self.lines, ''.join(self.lines)
                left = deadline - time.monotonic()
                assert left > 0, f'no {pattern!r} >= {count}: {"".join(self.lines)}'
                self.changed.wait(left)

    def children(self) -> list[psutil.Process]:
        return psutil.Process(self.proc.pid).children(recursive=True)


def _interrupt(args: list[str], pattern: str, count: int) -> int:
    """Start ``fjr ARGS``, wait for ``count`` finished, send one SIGINT; the count seen.

    The command must exit 130 and leave no worker process behind.
    """
    cmd = _Command(args)
    done = cmd.wait_for(pattern, count)
    workers = cmd.children()
    assert len(workers) >= 2
    cmd.proc.send_signal(signal.SIGINT)
    assert cmd.proc.wait(EXIT_WITHIN_S) == 130
    _, alive = psutil.wait_procs(workers, timeout=EXIT_WITHIN_S)
    assert not alive, f'worker processes survived: {alive}'
    return done


def test_one_sigint_ends_tune_with_its_workers_and_keeps_the_trials(tmp_path):
    out = tmp_path / 't'
    done = _interrupt(
        [
            'tune',
            'sim1',
            '--duration',
            '2',
            '--report-every',
            '0.5',
            '--trials',
            '400',
            '--workers',
            '2',
            '--out',
            str(out),
        ],
        r'tune: (\d+)/400 trials finished',
        3,
    )
    study = optuna.load_study(study_name='fjr-tune', storage=f'sqlite:///{out / "study.db"}')
    assert done <= len(study.get_trials()) < 400
    summary = json.loads((out / 'tune.json').read_text())
    assert summary['interrupted'] and summary['trials'] == len(study.get_trials())
    # no figure after a Ctrl-C (the exit is prompt); the hint says how to get it
    assert not (out / 'convergence.png').exists()


def test_one_sigint_ends_sweep_with_its_workers_and_keeps_the_runs(tmp_path):
    out = tmp_path / 's'
    done = _interrupt(
        [
            'sweep',
            'sim1',
            '--duration',
            '2',
            '--no-bag',
            '--workers',
            '2',
            '--vary',
            'kp=' + ','.join(str(400 + i) for i in range(200)),
            '--out',
            str(out),
        ],
        r'sweep: (\d+)/200 runs done',
        2,
    )
    rows = list(csv.DictReader((out / 'results.csv').open()))
    assert done <= len(rows) < 200
    # a run that finished as the signal came is kept too (its row.json; a resume reads it)
    assert {r['run_id'] for r in rows} <= {p.parent.name for p in out.glob('runs/*/row.json')}


def test_a_killed_tuning_resumes_without_rerunning_a_trial_and_ends_as_if_uninterrupted(tmp_path):
    args = [
        'sim1',
        '--duration',
        '0.5',
        '--report-every',
        '0.1',
        '--trials',
        '24',
        '--batch',
        '4',
        '--seed',
        '2',
        '--workers',
        '2',
    ]
    cmd = _Command(['tune', *args, '--out', str(tmp_path / 'killed')])
    cmd.wait_for(r'tune: (\d+)/24 trials finished', 6)
    os.killpg(cmd.proc.pid, signal.SIGKILL)
    cmd.proc.wait(EXIT_WITHIN_S)
    storage = f'sqlite:///{tmp_path / "killed" / "study.db"}'
    before = {
        (t.user_attrs['batch'], t.user_attrs['slot']): t.user_attrs['wall_s']
        for t in optuna.load_study(study_name='fjr-tune', storage=storage).get_trials()
    }
    assert 6 <= len(before) < 24
    assert main(['tune', *args, '--quiet', '--out', str(tmp_path / 'killed')]) == 0
    after = optuna.load_study(study_name='fjr-tune', storage=storage).get_trials()
    keys = [(t.user_attrs['batch'], t.user_attrs['slot']) for t in after]
    assert len(keys) == len(set(keys)) == 24  # no trial twice
    assert {k: t.user_attrs['wall_s'] for k, t in zip(keys, after) if k in before} == before
    resumed = json.loads((tmp_path / 'killed' / 'tune.json').read_text())
    assert (resumed['kept'], resumed['ran_now']) == (len(before), 24 - len(before))
    assert main(['tune', *args, '--quiet', '--out', str(tmp_path / 'whole')]) == 0
    whole = json.loads((tmp_path / 'whole' / 'tune.json').read_text())
    assert (resumed['best'], resumed['best_score']) == (whole['best'], whole['best_score'])
    assert _history(tmp_path / 'killed') == _history(tmp_path / 'whole')


def test_dask_gives_the_local_pools_trials(tmp_path, dask_cluster):  # noqa: F811
    kw = dict(trials=8, batch=4, seed=4, **FAST)
    tune('sim1', tmp_path / 'local', workers=2, **kw)
    tune('sim1', tmp_path / 'dask', scheduler=dask_cluster, **kw)
    assert _history(tmp_path / 'dask') == _history(tmp_path / 'local')
