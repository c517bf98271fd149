"""Errors raised by the controller side (part of the public API)."""


class ControllerError(Exception):
    """Base class of every error raised by :mod:`fjr_controller`."""


class ControllerParameterError(ControllerError, ValueError):
    """A gain, limit or trajectory parameter is invalid; the message names the parameter."""


class NonFiniteOutputError(ControllerError, ArithmeticError):
    """Inputs made a law step non-finite; the law's state was left unchanged."""
