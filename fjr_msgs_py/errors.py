"""Errors of the ground floor: the topic contract's, and the base class of every tool error."""


class ContractError(ValueError):
    """A message does not satisfy the topic contract (names, lengths, finiteness, stamps)."""


class FjrError(Exception):
    """Base class of every tool error; the CLI prints its message and exits non-zero."""
