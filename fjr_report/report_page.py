"""The reports' pages: Markdown embedding figures, and that Markdown as a self-contained HTML page.

:func:`figure_markdown` writes ``![title](file)`` and a caption per figure;
:func:`markdown_to_html` renders Markdown with markdown-it-py (its ``js-default`` preset:
CommonMark plus GitHub-style pipe tables, raw HTML escaped, no typographic replacements), and
:func:`markdown_page` wraps it in a document with inline CSS. Table cells holding a number
(``'0.0123'``, ``'1.5e-03'``, ``'12.5'`` of a percentage column) get ``class="num"`` and are
right-aligned.
"""

from __future__ import annotations

from collections.abc import Iterable, MutableMapping, Sequence
from dataclasses import dataclass
import html
import math
from typing import TYPE_CHECKING, Any

from markdown_it import MarkdownIt
from markdown_it.renderer import RendererHTML
from markdown_it.token import Token
from markdown_it.utils import OptionsDict

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class FigureSpec:
    """One figure of a report.

    Attributes
    ----------
    key : str
        File stem suffix (``tracking_error`` …).
    title : str
        Short title (used as image alt text).
    caption : str
        Caption shown under the image in ``report.md`` and ``index.html``.
    figure : Figure
        The matplotlib figure (Agg canvas attached).
    """

    key: str
    title: str
    caption: str
    figure: Figure


def to_float(text: Any) -> float | None:
    """The finite number ``text`` spells, else None (``'1.5'`` -> 1.5, ``'nan'`` -> None)."""
    try:
        v = float(str(text).strip())
    except ValueError:
        return None
    return v if math.isfinite(v) else None


class _ReportRenderer(RendererHTML):
    """markdown-it-py's HTML renderer; a table cell holding a number gets ``class="num"``."""

    def td_open(
        self,
        tokens: Sequence[Token],
        idx: int,
        options: OptionsDict,
        env: MutableMapping[str, Any],
    ) -> str:
        """``<td>``, with ``class="num"`` when the cell's text is a number (``%`` ignored)."""
        cell = tokens[idx + 1].content if idx + 1 < len(tokens) else ''
        if to_float(cell.replace('%', '')) is not None:
            tokens[idx].attrJoin('class', 'num')
        return self.renderToken(tokens, idx, options, env)


_MARKDOWN = MarkdownIt('js-default', renderer_cls=_ReportRenderer)


def markdown_to_html(md: str) -> str:
    r"""HTML body of a report's Markdown (markdown-it-py, CommonMark with pipe tables).

    Parameters
    ----------
    md : str
        Markdown: headings, paragraphs, lists, ``![alt](src)`` images, code spans,
        emphasis and pipe tables (``\|`` in a cell is a literal ``|``). Raw HTML is
        shown as text, not passed through.

    Returns
    -------
    str
        The HTML fragment.
    """
    return _MARKDOWN.render(md)


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px;
       padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left;
         vertical-align: top; }
th { background: #eee; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tbody tr:nth-child(even) { background: #f8f8f8; }
p:has(> img) { margin: 1.5em 0 0.3em 0; }
img { max-width: 100%; height: auto; border: 1px solid #ddd; }
p em { color: #444; }
code { background: #f3f3f3; padding: 0 0.2em; }
"""


def html_page(title: str, body: str) -> str:
    """A self-contained HTML document (inline CSS) around ``body``."""
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f'<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n'
        f'{body}</body>\n</html>\n'
    )


def markdown_page(title: str, md: str) -> str:
    """``md`` rendered as a self-contained HTML document titled ``title``."""
    return html_page(title, markdown_to_html(md))


def figure_markdown(
    files: Iterable[tuple[str, FigureSpec | tuple[str, str]]], start: int = 1
) -> str:
    """Markdown embedding figures: ``![title](file)`` then ``*Figure k. caption*``.

    Parameters
    ----------
    files : iterable of (str, FigureSpec or (str, str))
        Per figure its file name (relative to the page) and its
        :class:`FigureSpec` or ``(title, caption)``.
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
