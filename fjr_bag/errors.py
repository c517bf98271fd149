"""Errors of recording and of the bag format."""

from fjr_msgs_py.errors import FjrError


class BagError(FjrError):
    """A bag cannot be read or lacks a topic the tool needs."""
