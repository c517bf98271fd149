"""Errors raised while converting messages of the topic contract."""


class ContractError(ValueError):
    """A message does not satisfy the topic contract (names, lengths, finiteness, stamps)."""
