"""fjr as a library: simulate Fateh's voltage control of a flexible-joint arm from Python.

>>> import fjr
>>> run = fjr.simulate(fjr.load_scenario('sim1'), duration=2.0)
>>> run.metrics()['joints']['joint1']['max_abs_error_rad']  # doctest: +SKIP

The names below are the stable API (docs/python_api.md). ``import fjr`` itself is cheap: the
simulator, NumPy and Numba are loaded on the first use of a name.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    'LatencyModel',
    'Run',
    'Scenario',
    'TuneResult',
    'load_scenario',
    'read_run',
    'simulate',
    'sweep',
    'tune',
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from fjr import api

        return getattr(api, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def __dir__() -> list[str]:
    return sorted(__all__)
