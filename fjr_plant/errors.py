"""Errors raised by the plant model (part of the public API)."""


class PlantError(Exception):
    """Base class of every error raised by :mod:`fjr_plant`."""


class PlantParameterError(PlantError, ValueError):
    """A physical or integrator parameter is missing, of the wrong shape or out of range."""


class PlantDivergedError(PlantError, ArithmeticError):
    """The integrated state became non-finite or left its stated bounds."""


class UrdfError(PlantParameterError):
    """A robot description (URDF) cannot be read or is not a chain fjr can model."""


#: Exit codes of the plant node (and of ``fjr simulate`` for a diverged run).
EXIT_DIVERGED = 3
#: Lockstep: a controller did not answer within ``lockstep.command_timeout_s``.
EXIT_NO_COMMAND = 4
#: The graph was not ready within ``lockstep.startup_timeout_s``.
EXIT_NOT_READY = 5
