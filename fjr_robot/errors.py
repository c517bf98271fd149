"""Errors raised by the robot's parameters, description and dynamics, and by the plant model.

One family (:class:`PlantError`) for :mod:`fjr_robot` and :mod:`fjr_plant` (part of the
public API); the exit codes are :class:`fjr_msgs_py.exit_codes.ExitCode`'s members.
"""


class PlantError(Exception):
    """Base class of every error raised by :mod:`fjr_plant` and :mod:`fjr_robot`."""


class PlantParameterError(PlantError, ValueError):
    """A physical or integrator parameter is missing, of the wrong shape or out of range."""


class UrdfError(PlantParameterError):
    """A robot description (URDF) cannot be read or is not a chain fjr can model."""


class PlantDivergedError(PlantError, ArithmeticError):
    """The integrated state became non-finite or left its stated bounds."""
