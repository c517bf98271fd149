"""Errors of scenarios and of the offline simulator."""

from fjr_msgs_py.errors import FjrError


class ScenarioError(FjrError, ValueError):
    """A scenario or params file is missing, malformed or names an unknown parameter."""
