"""Test support: every message of a bag, raw, per topic (to compare bags byte for byte)."""

from __future__ import annotations

from pathlib import Path


def bag_messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Topic -> [(log time [ns], CDR bytes)] of every message in a bag, in the file's order."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with next(Path(bag).glob('*.mcap')).open('rb') as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((m.log_time, bytes(m.data)))
    return out
