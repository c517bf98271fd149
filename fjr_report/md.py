"""Markdown text helpers that need no Markdown renderer (the tables of every report)."""

from __future__ import annotations


def md_cell(text: str) -> str:
    r"""``text`` for a Markdown table cell: ``|`` escaped, line breaks made spaces.

    ``'max|e|'`` becomes ``'max\|e\|'``, which renders as ``max|e|`` in one cell.
    """
    return text.replace('|', '\\|').replace('\n', ' ')
