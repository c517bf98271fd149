"""Errors of the ``fjr`` command: its usage exit code; the tools' errors, re-exported.

Each error is defined by its package: :class:`FjrError` (the base class) in
:mod:`fjr_msgs_py.errors`, :class:`ScenarioError` in :mod:`fjr_sim.errors`, :class:`BagError`
and ``EXIT_RECORD_FAILED`` in :mod:`fjr_bag.errors`.
"""

from fjr_bag.errors import BagError, EXIT_RECORD_FAILED
from fjr_msgs_py.errors import FjrError
from fjr_msgs_py.exit_codes import ExitCode
from fjr_sim.errors import ScenarioError

__all__ = ['BagError', 'EXIT_RECORD_FAILED', 'EXIT_USAGE', 'FjrError', 'ScenarioError']

#: Exit code of ``fjr`` for a refused command (bad argument, scenario, parameter, a failed
#: graph); the nodes use the same code for a bad parameter.
EXIT_USAGE = ExitCode.USAGE
