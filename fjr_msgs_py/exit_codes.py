"""Every exit code of fjr's processes (``fjr`` and the nodes), in one table.

:class:`ExitCode` is that table; the modules that return a code name its members
(``ExitCode.RECORD_FAILED``, no aliases: a test looks for them). docs/safety.md's exit-code
table is :func:`exit_code_table` (a test compares them).
"""

from __future__ import annotations

from enum import IntEnum, unique


@unique
class ExitCode(IntEnum):
    """Exit status of an fjr process (an ``int``: ``sys.exit(ExitCode.DIVERGED)`` exits 3).

    Each member's ``__doc__`` says when a process returns it.
    """

    def __new__(cls, value: int, doc: str) -> ExitCode:
        """The member of ``value``, documented by ``doc``."""
        member = int.__new__(cls, value)
        member._value_ = value
        member.__doc__ = doc
        return member

    OK = (
        0,
        (
            'The run reached its duration or the command completed; also a node stopped by '
            'SIGINT/SIGTERM (after its clean-up).'
        ),
    )
    USAGE = (
        2,
        (
            'Refused or failed: `fjr` given a bad argument, scenario, params file or '
            'parameter, or a node graph that failed (the message names the process and '
            'its code); a node given a bad parameter at start-up (missing, wrong type, out '
            'of range), naming it.'
        ),
    )
    DIVERGED = (
        3,
        (
            'The plant state became non-finite or left its `limits.*` bounds (in `fjr '
            'simulate` also: a law output became non-finite): the run stopped at the '
            'last good state, the recording up to it is kept.'
        ),
    )
    NO_COMMAND = (
        4,
        (
            'Lockstep: a controller did not answer within '
            '`lockstep.command_timeout_s` (step 0: `lockstep.startup_timeout_s`); the '
            'plant names the joint and the step. The controller manager: no reference '
            'window within its timeout (is the trajectory node running?).'
        ),
    )
    NOT_READY = (
        5,
        (
            'The graph (every state subscriber and command publisher) was not ready '
            'within `lockstep.startup_timeout_s`.'
        ),
    )
    FOREIGN_PUBLISHER = (
        6,
        (
            'A foreign publisher on a consumed topic with `foreign_publishers '
            '= stop`: the consuming node names topic and node and ends the '
            'run (the real-time plant puts 0 V on the affected motors first).'
        ),
    )
    HARDWARE_FAULT = (
        7,
        (
            'The controller manager stopped on a hardware fault: a `read`/'
            '`write` error, a call past `fault_detection.io_deadline_s`, a '
            'non-finite, frozen or past sample (with `on_fault = hold`: when it '
            'is stopped after one); 0 V was written to every motor first and the '
            'fault (kind and joints) is named on `/diagnostics` (ERROR) and in '
            'the last line. With `on_fault = hold_joint` a non-finite or frozen '
            'joint got 0 V from that sample on while the others ran to the end.'
        ),
    )
    THRESHOLDS = (
        8,
        (
            'A real-time run whose loop statistics crossed an error threshold '
            '(served fraction, sample->command latency p99, chatter), judged by the '
            "loop's owner: the controller manager, or the plant node of the six-process "
            'graph (the same `thresholds.*` parameters); the last line names each one.'
        ),
    )
    RECORD_FAILED = (
        9,
        (
            'The recorder could not write its bag (a full disk, an I/O error): it '
            'stopped at the first failed write naming the bag, the error and the '
            '`fjr bag recover` command; `fjr run` then ends the graph.'
        ),
    )
    CONTROLLER_FAULT = (
        10,
        (
            'The controller manager stopped on a controller fault: a hosted '
            "controller's `update` raised or answered a non-finite voltage; 0 "
            'V on every motor (`on_controller_fault = stop`), or on its joint '
            'while the others ran on to the end (`hold_joint`); named on '
            '`/diagnostics` (ERROR) and in the last line.'
        ),
    )
    COMMAND_NOT_FOUND = (
        127,
        ("`fjr domain -- CMD` could not start CMD (not found; the shell's convention)."),
    )
    INTERRUPTED = (
        130,
        (
            '`fjr` stopped by Ctrl-C in a command that does not handle it itself '
            "(128 + SIGINT, the shell's convention); `fjr run` stops its graph "
            'and returns 2 instead.'
        ),
    )


def exit_code_table() -> str:
    """The Markdown table of :class:`ExitCode` (for docs/safety.md): code, name, meaning."""
    lines = ['| code | name | meaning |', '|---|---|---|']
    for code in ExitCode:
        meaning = (code.__doc__ or '').replace('|', '\\|')
        lines.append(f'| {code.value} | `{code.name}` | {meaning} |')
    return '\n'.join(lines)
