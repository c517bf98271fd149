"""bench.readme_table: the README's issue-20 table from a bench JSON document."""

from __future__ import annotations

from bench.__main__ import evaluate_targets
from bench.readme_table import table


def test_the_table_shows_each_figure_with_its_verdict():
    doc = {
        'manager': {
            'lockstep': {
                'duration_s': 10.0,
                'simulate': {'whole_command_wall_s': 2.0},
                'manager': {'whole_command_wall_s': 3.0, 'bit_identical_to_simulate': True},
                'six_processes': {'whole_command_wall_s': 10.0},
                'ratio_manager_over_simulate': 1.5,
                'cpu_ratio_manager_over_simulate': 1.4,
                'ratio_six_processes_over_simulate': 5.0,
            }
        },
        'topic_bridge': {
            'manager_realtime': {
                'answered_fraction': 0.995,
                'sample_to_command_ms': {'p99_ms': 0.6},
            },
            'ratio_p99_manager_over_pingpong_mean': 1.6,
            'manager_realtime_combined': {
                'answered_fraction': 0.999,
                'sample_to_command_ms': {'p99_ms': 0.5},
            },
            'ratio_p99_manager_combined_over_pingpong_mean': 1.25,
            'ratio_p99_manager_best_over_pingpong_mean': 1.25,
            'best_mode': 'combined',
            'answered_fraction_best_mode': 0.999,
        },
    }
    doc['targets'] = evaluate_targets(doc)
    rows = table(doc).splitlines()
    manager = next(r for r in rows if 'manager / `fjr simulate`' in r)
    assert '3.0 s / 2.0 s = **1.50×** (CPU 1.40×)' in manager and manager.endswith('| yes |')
    six = next(r for r in rows if 'six processes' in r)
    assert '**5.00×**' in six and six.endswith('| **no** |')
    assert next(r for r in rows if 'answered' in r).endswith('99.50 % | ≥ 99 % | yes |')
    assert next(r for r in rows if 'the ping-pong p99' in r).endswith('| **no** |')
    combined = next(r for r in rows if 'joint_commands_topic' in r)
    assert '99.90 %' in combined and '1.25×' in combined and combined.endswith('| yes |')
    # the targets judge the better command mode and show both
    t = doc['targets']['topic_bridge_latency_ratio']
    assert t['met'] and t['best_mode'] == 'combined' and t['ratio_per_joint'] == 1.6
    assert doc['targets']['topic_bridge_answered']['met']
    served = next(r for r in rows if 'SimPlant, real time' in r and 'served' in r)
    assert '| - |' in served  # not measured: no verdict
