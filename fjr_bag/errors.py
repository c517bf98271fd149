"""Errors of recording and of the bag format."""

from fjr_msgs_py.errors import FjrError
from fjr_msgs_py.exit_codes import ExitCode

#: Exit code of the recorder when it cannot write its bag (a full disk, an I/O error).
EXIT_RECORD_FAILED = ExitCode.RECORD_FAILED


class BagError(FjrError):
    """A bag cannot be read or lacks a topic the tool needs."""
