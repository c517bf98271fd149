"""``fjr bag``: tools for bag directories (``fjr bag recover DIR``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def cmd_bag_recover(args: argparse.Namespace) -> int:
    """Rewrite an unfinalised bag (recorder killed, disk full) as a closed one.

    Every message of the damaged bag's complete MCAP chunks (and the complete messages at
    the start of a truncated last chunk) goes, in file order, into a new bag directory with
    MCAP summary, indexes and metadata.yaml, which rosbags' AnyReader and the mcap
    library's readers open. The damaged bag is not modified. Prints what was salvaged.
    """
    from fjr_bag.bag_repair import recover_bag

    report = recover_bag(Path(args.dir), Path(args.out) if args.out else None)
    print(report.summary())
    return 0


def add_bag_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``bag recover DIR [--out OUT]`` to ``sub`` (what ``add_subparsers`` returned)."""
    p = sub.add_parser(
        'bag',
        help='bag tools: recover an unfinalised bag',
        description='Tools for fjr bags (rosbag2 directories, MCAP storage).',
    )
    tools = p.add_subparsers(dest='bag_command', required=True, metavar='TOOL')
    r = tools.add_parser(
        'recover',
        help='rewrite an unfinalised bag as a closed one',
        description=cmd_bag_recover.__doc__,
    )
    r.add_argument('dir', metavar='DIR', help='the damaged bag directory (or its .mcap file)')
    r.add_argument(
        '--out',
        default=None,
        metavar='OUT',
        help='the closed bag directory to create (default DIR-recovered)',
    )
    r.set_defaults(func=cmd_bag_recover)
    return p
