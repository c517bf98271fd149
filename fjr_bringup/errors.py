"""Errors of the tools (scenario loading, simulation, recording, reporting)."""

from fjr_msgs_py.exit_codes import ExitCode

#: Exit code of ``fjr`` for a refused command (bad argument, scenario, parameter, a failed
#: graph); the nodes use the same code for a bad parameter.
EXIT_USAGE = ExitCode.USAGE
#: Exit code of the recorder when it cannot write its bag (a full disk, an I/O error).
EXIT_RECORD_FAILED = ExitCode.RECORD_FAILED


class FjrError(Exception):
    """Base class of every tool error; the CLI prints its message and exits non-zero."""


class ScenarioError(FjrError, ValueError):
    """A scenario or params file is missing, malformed or names an unknown parameter."""


class BagError(FjrError):
    """A bag cannot be read or lacks a topic the tool needs."""
