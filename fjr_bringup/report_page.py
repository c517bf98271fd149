"""The reports' pages: Markdown embedding figures, and that Markdown as a self-contained HTML page.

:func:`figure_markdown` writes ``![title](file)`` and a caption per figure;
:func:`markdown_page` renders a report's Markdown as ``index.html`` (inline CSS).
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Iterable
from typing import Any, TYPE_CHECKING

if TYPE_CHECKING:
    from fjr_bringup.figures import FigureSpec


def to_float(text: Any) -> float | None:
    """The finite number ``text`` spells, else None (``'1.5'`` -> 1.5, ``'nan'`` -> None)."""
    try:
        v = float(str(text).strip())
    except ValueError:
        return None
    return v if math.isfinite(v) else None


_SEP_CELL = re.compile(r'^\s*:?-{3,}:?\s*$')
_IMAGE = re.compile(r'^!\[([^\]]*)\]\(([^)\s]+)\)$')


def split_table_row(line: str, n_cols: int | None = None) -> list[str]:
    r"""Cells of one Markdown table row.

    A cell boundary is a ``|`` with white space on both sides (or at the line ends); a ``|``
    touching text (``max|e|``) or escaped (``\\|``) belongs to the cell. When that does not
    give ``n_cols`` cells but a plain split on every ``|`` does, the plain split wins.
    """
    s = line.strip()
    s = s.removeprefix('|')
    s = s[:-1] if s.endswith('|') and not s.endswith('\\|') else s
    s = s.replace('\\|', '\x00')
    cells = [c.strip().replace('\x00', '|') for c in re.split(r'(?<=\s)\|(?=\s)', f' {s} ')]
    if n_cols is not None and len(cells) != n_cols:
        plain = [c.strip().replace('\x00', '|') for c in s.split('|')]
        if len(plain) == n_cols:
            return plain
        if len(cells) > n_cols:
            cells = cells[:n_cols - 1] + [' | '.join(cells[n_cols - 1:])]
        cells += [''] * (n_cols - len(cells))
    return cells


def _inline(text: str) -> str:
    """Escape HTML, then render ``**bold**``, ``*em*`` and ```code```."""
    out = html.escape(text, quote=False)
    out = re.sub(r'`([^`]+)`', r'<code>\1</code>', out)
    out = re.sub(r'\*\*(.+?)\*\*', r'<strong>\1</strong>', out)
    out = re.sub(r'(?<![\w*])\*(?!\s)([^*]+?)\*(?![\w*])', r'<em>\1</em>', out)
    return out


def _is_table_start(lines: list[str], i: int) -> bool:
    if i + 1 >= len(lines) or not lines[i].lstrip().startswith('|'):
        return False
    sep = lines[i + 1].strip()
    if not sep.startswith('|'):
        return False
    return all(_SEP_CELL.match(c) for c in sep.strip('|').split('|'))


def _num_class(cell: str) -> str:
    return ' class="num"' if to_float(cell.replace('%', '')) is not None else ''


def markdown_to_html(md: str) -> str:
    """HTML body of the Markdown subset the reports use.

    Handles ATX headings, pipe tables, images on their own line (``![alt](src)``),
    paragraphs, ``- `` lists and the inline ``**bold**``, ``*em*`` and ```code```.
    """
    lines = md.splitlines()
    out: list[str] = []
    para: list[str] = []

    def flush() -> None:
        if para:
            out.append('<p>' + _inline(' '.join(para)) + '</p>')
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if not stripped:
            flush()
            i += 1
            continue
        m = re.match(r'^(#{1,6})\s+(.*)$', stripped)
        if m:
            flush()
            level = len(m.group(1))
            out.append(f'<h{level}>{_inline(m.group(2))}</h{level}>')
            i += 1
            continue
        if _is_table_start(lines, i):
            flush()
            n_cols = len(lines[i + 1].strip().strip('|').split('|'))
            head = split_table_row(lines[i], n_cols)
            rows = []
            i += 2
            while i < len(lines) and lines[i].lstrip().startswith('|'):
                rows.append(split_table_row(lines[i], n_cols))
                i += 1
            out.append('<table>')
            out.append('<thead><tr>' + ''.join(f'<th>{_inline(c)}</th>' for c in head)
                       + '</tr></thead>')
            out.append('<tbody>')
            for r in rows:
                out.append('<tr>' + ''.join(f'<td{_num_class(c)}>{_inline(c)}</td>'
                                            for c in r) + '</tr>')
            out.append('</tbody></table>')
            continue
        m = _IMAGE.match(stripped)
        if m:
            flush()
            alt, src = m.group(1), m.group(2)
            out.append(f'<figure><img src="{html.escape(src)}" alt="{html.escape(alt)}">'
                       '</figure>')
            i += 1
            continue
        if stripped.startswith('- '):
            flush()
            out.append('<ul>')
            while i < len(lines) and lines[i].strip().startswith('- '):
                out.append(f'<li>{_inline(lines[i].strip()[2:])}</li>')
                i += 1
            out.append('</ul>')
            continue
        para.append(stripped)
        i += 1
    flush()
    return '\n'.join(out) + '\n'


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px;
       padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left;
         vertical-align: top; }
th { background: #eee; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tbody tr:nth-child(even) { background: #f8f8f8; }
figure { margin: 1.5em 0 0.3em 0; }
img { max-width: 100%; height: auto; border: 1px solid #ddd; }
p em { color: #444; }
code { background: #f3f3f3; padding: 0 0.2em; }
"""


def html_page(title: str, body: str) -> str:
    """A self-contained HTML document (inline CSS) around ``body``."""
    return ('<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n'
            f'{body}</body>\n</html>\n')


def markdown_page(title: str, md: str) -> str:
    """``md`` rendered as a self-contained HTML document titled ``title``."""
    return html_page(title, markdown_to_html(md))


def figure_markdown(files: Iterable[tuple[str, FigureSpec | tuple[str, str]]],
                    start: int = 1) -> str:
    """Markdown embedding figures: ``![title](file)`` then ``*Figure k. caption*``.

    Parameters
    ----------
    files : iterable of (str, FigureSpec or (str, str))
        Per figure its file name (relative to the page) and its
        :class:`~fjr_bringup.figures.FigureSpec` or ``(title, caption)``.
    start : int, optional
        Number of the first figure.

    Returns
    -------
    str
        The Markdown, one image and caption paragraph per figure.
    """
    parts = []
    for k, (name, spec) in enumerate(files, start):
        title, caption = spec if isinstance(spec, tuple) else (spec.title, spec.caption)
        parts.append(f'![{title}]({name})\n\n*Figure {k}. {caption}*\n')
    return '\n'.join(parts)
