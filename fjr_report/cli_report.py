"""Sub-commands ``fjr compare`` and ``fjr export`` (added to the ``fjr`` parser by cli.py)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Sequence


def prepare_out(
    out: Path | None, force: bool, inputs: Sequence[Path] = (), resumable: bool = False
) -> None:
    """The one rule for output directories: a non-empty one is refused unless ``--force``.

    ``--force`` empties it first (never one that holds an input of the command); a
    ``resumable`` command (sweep, tune) checks a non-empty one itself: the same job resumes.

    Raises
    ------
    FjrError
        When ``out`` exists and is not empty (and no ``--force``), is not a directory, or
        ``--force`` would delete an input.
    """
    import shutil

    from fjr_msgs_py.errors import FjrError

    if out is None or not out.exists():
        return
    if not out.is_dir():
        raise FjrError(f'{out} exists and is not a directory')
    if not any(out.iterdir()):
        return
    if not force:
        if resumable:
            return
        raise FjrError(
            f'{out} exists and is not empty; give --force to replace its contents, '
            'or choose a new --out'
        )
    held = [i for i in inputs if Path(i).resolve().is_relative_to(out.resolve())]
    if held:
        raise FjrError(f'--force would delete {held[0]}, an input of this command, with {out}')
    shutil.rmtree(out)


def add_force(p: argparse.ArgumentParser, what: str = 'the output directory') -> None:
    """``--force``: replace a non-empty output directory (the rule of :func:`prepare_out`)."""
    p.add_argument(
        '--force',
        action='store_true',
        help=f'replace the contents of {what} if it exists and is not empty (default: refuse)',
    )


def cmd_compare(args: argparse.Namespace) -> int:
    """Several runs side by side: metrics table, and overlaid figures with --out."""
    from fjr_report.compare import compare_report

    out = Path(args.out) if args.out is not None else None
    prepare_out(out, args.force, args.dirs)
    table, written = compare_report(args.dirs, args.joint, out)
    print(table)
    for path in written:
        print(f'written: {path}')
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """A bag's topics as tidy CSV files, one per topic family."""
    from fjr_report.export import export_csv

    prepare_out(Path(args.csv), args.force, [args.dir])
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
    p = sub.add_parser(
        'compare',
        help='several runs side by side (e.g. the Sim 2 ε sweep)',
        description=cmd_compare.__doc__,
    )
    add_runs_arguments(
        p,
        'bag directories or directories containing bags; one run per bag',
        'write compare.md, compare.html and the overlay PNGs there',
    )
    p.add_argument(
        '--joint',
        default=None,
        metavar='JOINT',
        help='compare this joint only, e.g. joint2 (default: every joint)',
    )
    add_force(p, 'REPORT_DIR')
    p.set_defaults(func=cmd_compare)
    return p


def add_export_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``export DIR --csv OUT`` to ``sub`` (what ``add_subparsers`` returned); return it."""
    p = sub.add_parser(
        'export',
        help='export a bag as CSV files (one per topic family)',
        description=cmd_export.__doc__,
    )
    p.add_argument(
        'dir', type=Path, metavar='DIR', help='a bag directory or a run directory containing bags'
    )
    p.add_argument(
        '--csv',
        required=True,
        metavar='OUT',
        help='output directory for joint_states.csv, motor_states.csv, ...',
    )
    add_force(p, 'OUT')
    p.set_defaults(func=cmd_export)
    return p
