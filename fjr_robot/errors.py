"""Errors raised by the robot's parameters and description (part of the public API).

:mod:`fjr_plant.errors` re-exports them with the plant's own :class:`PlantDivergedError`.
"""


class PlantError(Exception):
    """Base class of every error raised by :mod:`fjr_plant` and :mod:`fjr_robot`."""


class PlantParameterError(PlantError, ValueError):
    """A physical or integrator parameter is missing, of the wrong shape or out of range."""


class UrdfError(PlantParameterError):
    """A robot description (URDF) cannot be read or is not a chain fjr can model."""
