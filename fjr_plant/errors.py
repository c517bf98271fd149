"""Errors raised by the plant model (part of the public API)."""

from fjr_msgs_py.exit_codes import ExitCode
# the parameter errors are the robot's (fjr_robot.errors), re-exported: one family
from fjr_robot.errors import PlantError, PlantParameterError, UrdfError

__all__ = ['EXIT_DIVERGED', 'EXIT_NO_COMMAND', 'EXIT_NOT_READY', 'PlantDivergedError',
           'PlantError', 'PlantParameterError', 'UrdfError']


class PlantDivergedError(PlantError, ArithmeticError):
    """The integrated state became non-finite or left its stated bounds."""


#: Exit codes of the plant node (and of ``fjr simulate`` for a diverged run): aliases of
#: :class:`~fjr_msgs_py.exit_codes.ExitCode` members.
EXIT_DIVERGED = ExitCode.DIVERGED
EXIT_NO_COMMAND = ExitCode.NO_COMMAND
EXIT_NOT_READY = ExitCode.NOT_READY
