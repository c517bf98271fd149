"""The README's links resolve, and every docs page is in the MkDocs navigation."""

from __future__ import annotations

from pathlib import Path
import re

import yaml

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r'\]\(([^)#\s]+)(#[^)\s]*)?\)')


def _anchors(page: Path) -> set[str]:
    """MkDocs' toc slugs of a page's headings (lower case, punctuation dropped, '-' joined)."""
    out = set()
    for line in page.read_text().splitlines():
        if line.startswith('#'):
            title = line.lstrip('#').strip().lower()
            slug = re.sub(r'[^\w\s-]', '', title)
            out.add(re.sub(r'[\s]+', '-', slug.strip()))
    return out


def test_every_relative_link_of_the_readme_resolves():
    text = (ROOT / 'README.md').read_text()
    links = [
        (m.group(1), m.group(2))
        for m in LINK.finditer(text)
        if not m.group(1).startswith(('http://', 'https://', 'mailto:'))
    ]
    assert links, 'the README links to its docs pages'
    for target, anchor in links:
        path = ROOT / target
        assert path.exists(), f'README.md links to {target}, which does not exist'
        if anchor and path.suffix == '.md':
            assert anchor[1:] in _anchors(path), f'README.md: no heading {anchor} in {target}'


def test_every_docs_page_is_in_the_navigation():
    nav = yaml.safe_load((ROOT / 'mkdocs.yml').read_text())['nav']
    listed = {next(iter(entry.values())) for entry in nav}
    pages = {p.relative_to(ROOT / 'docs').as_posix() for p in (ROOT / 'docs').rglob('*.md')}
    assert pages <= listed, f'docs pages missing from mkdocs.yml nav: {sorted(pages - listed)}'
