"""``fjr report --out``: ``report.md``, the figures and ``index.html`` of recorded runs.

The report opens with the metrics and claims of :func:`fjr_report.report.report_text`, then
an overlay of every run's tracking errors (several runs) and per run its figures
(:func:`fjr_report.figures.run_figures`) and the arm GIF (unless ``gif=False``, ``fjr report
--no-gif``); a study (``fjr sweep``) has its own
report, :func:`fjr_report.study_report.write_study_report`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fjr_bag.bag import Run
from fjr_report.animation import write_arm_gif
from fjr_report.figures import fig_overlay, run_figures, save_figure
from fjr_report.labels import run_labels, slug
from fjr_report.report import find_bags
from fjr_report.report_page import figure_markdown, markdown_page
from fjr_sim.record import read_any


def _runs_for(dirs: Sequence[Path], rows: Sequence[dict[str, Any]]) -> list[Run]:
    """The runs behind ``rows`` (their ``bag`` keys), else every bag under ``dirs``."""
    bags = [Path(r['bag']) for r in rows if 'bag' in r]
    if len(bags) != len(rows) or not bags:
        bags = find_bags(dirs)
    return [read_any(b) for b in bags]


def write_report(
    out_dir: Path,
    dirs: list[Path],
    text: str,
    rows: list[dict],
    *,
    gif: bool = True,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Write ``report.md``, one PNG per figure and ``index.html`` into ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Report directory (created if needed; existing files of the same name are replaced).
    dirs : list of Path
        The bag directories the report covers (used when ``rows`` lack ``bag`` keys).
    text : str
        The Markdown of :func:`fjr_report.report.report_text` (metrics and claims); it
        opens ``report.md`` unchanged.
    rows : list of dict
        The runs' metrics from :func:`fjr_report.report.collect` (one per bag).
    gif : bool, optional
        Also draw each run's arm as a GIF (the slowest part: seconds per run); False writes
        none and the page names none.
    progress : callable, optional
        Called with one line before each artefact is made (``'sim1: figures…'``,
        ``'sim1: GIF…'``); e.g. :func:`fjr_report.report.stderr_progress`. None: silent.

    Returns
    -------
    Path
        The ``index.html`` written.
    """
    say = progress or (lambda line: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = _runs_for(dirs, rows)
    labels = run_labels(runs, rows if len(rows) == len(runs) else None)
    md = [text.rstrip('\n'), '', '## Figures', '']
    k = 1
    if len(runs) > 1:
        say(f'overlay of {len(runs)} runs…')
        fig = fig_overlay(runs, labels, None, 'error', 'joint tracking error e = θd − θ, all runs')
        name = 'overlay_tracking_error.png'
        save_figure(fig, out_dir / name)
        caption = (
            'Joint tracking errors e = θd − θ [rad] of all runs overlaid, one line per '
            'run (cf. paper Fig. 6).'
        )
        md += [
            '### All runs',
            '',
            figure_markdown([(name, ('Tracking error, all runs', caption))], k),
        ]
        k += 1
    for run, lab in zip(runs, labels):
        stem = slug(lab)
        say(f'{lab}: figures…')
        specs = run_figures(run, lab)
        files = []
        for spec in specs:
            name = f'{stem}_{spec.key}.png'
            save_figure(spec.figure, out_dir / name)
            files.append((name, spec))
        if gif:
            say(f'{lab}: GIF…')
        path = write_arm_gif(run, out_dir / f'{stem}_arm.gif', lab) if gif else None
        if path is not None:
            files.append(
                (
                    path.name,
                    (
                        'The arm',
                        'The arm following its reference: θ solid, '
                        'θd ghosted (link frames of the URDF, as /tf has them).',
                    ),
                )
            )
        where = (
            f'Bag: `{run.path}` ({run.info.get("mode", "?")} mode, '
            f'{len(run.joint_names)} joints, {run.t.size} samples).'
        )
        md += [f'### {lab}', '', where, '', figure_markdown(files, k)]
        k += len(files)
    report_md = '\n'.join(md).rstrip('\n') + '\n'
    (out_dir / 'report.md').write_text(report_md, encoding='utf-8')
    index = out_dir / 'index.html'
    index.write_text(markdown_page('fjr report', '# fjr report\n\n' + report_md), encoding='utf-8')
    return index
