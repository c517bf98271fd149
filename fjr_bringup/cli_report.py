"""Sub-commands ``fjr compare`` and ``fjr export`` (added to the ``fjr`` parser by cli.py)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def cmd_compare(args: argparse.Namespace) -> int:
    """Several runs side by side: metrics table, and overlaid figures with --out."""
    from fjr_bringup.compare import compare_report

    out = Path(args.out) if args.out is not None else None
    table, written = compare_report(args.dirs, args.joint, out)
    print(table)
    for path in written:
        print(f'written: {path}')
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """A bag's topics as tidy CSV files, one per topic family."""
    from fjr_bringup.export import export_csv

    for path in export_csv(Path(args.dir), Path(args.csv)):
        print(f'written: {path}')
    return 0


def add_runs_arguments(p: argparse.ArgumentParser, dirs_help: str, out_help: str) -> None:
    """The ``DIR...`` and ``--out REPORT_DIR`` arguments of ``report`` and ``compare``."""
    p.add_argument('dirs', nargs='+', type=Path, metavar='DIR', help=dirs_help)
    p.add_argument('--out', default=None, metavar='REPORT_DIR', help=out_help)


def add_compare_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``compare DIR DIR... [--joint J] [--out REPORT_DIR]`` to ``sub``; return it.

    ``sub`` is what ``ArgumentParser.add_subparsers`` returned.
    """
    p = sub.add_parser('compare', help='several runs side by side (e.g. the Sim 2 ε sweep)',
                       description=cmd_compare.__doc__)
    add_runs_arguments(p, 'bag directories or directories containing bags; one run per bag',
                       'write compare.md, compare.html and the overlay PNGs there')
    p.add_argument('--joint', default=None, metavar='JOINT',
                   help='compare this joint only, e.g. joint2 (default: every joint)')
    p.set_defaults(func=cmd_compare)
    return p


def add_export_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``export DIR --csv OUT`` to ``sub`` (what ``add_subparsers`` returned); return it."""
    p = sub.add_parser('export', help='export a bag as CSV files (one per topic family)',
                       description=cmd_export.__doc__)
    p.add_argument('dir', type=Path, metavar='DIR',
                   help='a bag directory or a run directory containing bags')
    p.add_argument('--csv', required=True, metavar='OUT',
                   help='output directory for joint_states.csv, motor_states.csv, ...')
    p.set_defaults(func=cmd_export)
    return p
