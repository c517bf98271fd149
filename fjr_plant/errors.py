"""Errors raised by the plant model (part of the public API)."""

from fjr_msgs_py.exit_codes import ExitCode


class PlantError(Exception):
    """Base class of every error raised by :mod:`fjr_plant`."""


class PlantParameterError(PlantError, ValueError):
    """A physical or integrator parameter is missing, of the wrong shape or out of range."""


class PlantDivergedError(PlantError, ArithmeticError):
    """The integrated state became non-finite or left its stated bounds."""


class UrdfError(PlantParameterError):
    """A robot description (URDF) cannot be read or is not a chain fjr can model."""


#: Exit codes of the plant node (and of ``fjr simulate`` for a diverged run): aliases of
#: :class:`~fjr_msgs_py.exit_codes.ExitCode` members.
EXIT_DIVERGED = ExitCode.DIVERGED
EXIT_NO_COMMAND = ExitCode.NO_COMMAND
EXIT_NOT_READY = ExitCode.NOT_READY
