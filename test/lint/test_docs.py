"""
The documentation's links and rooms.

README reaches every docs/ page in one click, no link is broken, and docs/layout.md names
every module.

A link is a markdown ``[text](target)`` or ``![alt](target)`` with a relative target; its file
must exist and its ``#anchor``, if any, must be a heading of that file (GitHub's slugs).
"""

from __future__ import annotations

from pathlib import Path
import re

from common import REPO_ROOT

README = REPO_ROOT / 'README.md'
DOCS = REPO_ROOT / 'docs'
LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)\)')
HEADING = re.compile(r'^#+\s+(.*)$', re.MULTILINE)
FENCE = re.compile(r'^```.*?^```', re.MULTILINE | re.DOTALL)


def prose(path: Path) -> str:
    """Return the markdown of ``path`` without its code blocks."""
    return FENCE.sub('', path.read_text(encoding='utf-8'))


def slug(heading: str) -> str:
    """Return GitHub's anchor of a heading: lower case, punctuation dropped, spaces to '-'."""
    return re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')


def relative_links(path: Path) -> list:
    """Return the relative link targets of ``path`` (no URLs, no in-page anchors)."""
    return [
        target
        for target in LINK.findall(prose(path))
        if not re.match(r'[a-z]+:', target) and not target.startswith('#')
    ]


def pages() -> list:
    return [README, *sorted(DOCS.glob('*.md'))]


def test_readme_links_every_docs_page():
    targets = relative_links(README)
    linked = {(README.parent / target.split('#')[0]).resolve() for target in targets}
    unlinked = [page.name for page in DOCS.glob('*.md') if page.resolve() not in linked]
    assert not unlinked, f'docs pages README does not link: {unlinked}'


def test_every_relative_link_and_anchor_resolves():
    broken = []
    for page in pages():
        for target in relative_links(page):
            file_part, _, anchor = target.partition('#')
            linked = (page.parent / file_part).resolve()
            if not linked.exists():
                broken.append(f'{page.name}: {target} (no such file)')
            elif anchor and anchor not in {slug(h) for h in HEADING.findall(prose(linked))}:
                broken.append(f'{page.name}: {target} (no such heading)')
    assert not broken, 'broken links:\n' + '\n'.join(broken)


def test_the_layout_page_names_every_module():
    layout = (DOCS / 'layout.md').read_text(encoding='utf-8')
    unnamed = [
        str(module.relative_to(REPO_ROOT))
        for package in ('psomdp_core', 'psomdp_ros')
        for module in sorted((REPO_ROOT / package).rglob('*.py'))
        if module.name != '__init__.py'
        and f'`{module.relative_to(REPO_ROOT / package).as_posix()}`' not in layout
    ]
    assert not unnamed, f'modules docs/layout.md does not name: {unnamed}'


def test_the_checks_see_links_and_headings():
    assert 'docs/algorithm.md' in relative_links(README)
    assert slug('Occupancy maps (nav2 map_server)') == 'occupancy-maps-nav2-map_server'
