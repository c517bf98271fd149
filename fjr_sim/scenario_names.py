"""Scenario ids, importable without loading a scenario (``fjr --help`` lists them)."""

from __future__ import annotations

#: The paper's scenarios (SPEC §4).
SCENARIO_NAMES: tuple[str, ...] = ('sim1', 'sim2', 'sim3', 'sim4', 'sim5', 'sim6')
#: Example scenarios beyond the paper, with the robot file each runs on (in config/).
EXAMPLE_SCENARIOS: dict[str, str] = {'arm6': 'arm6.urdf', 'sim1_hardware': 'robot.yaml'}
