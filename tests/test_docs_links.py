"""Every relative link and image in the README and docs points at a file or folder that exists,
and a link's #anchor into a Markdown page at one of its headings."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted(
    [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *(ROOT / "docs" / "results").rglob("*.md")]
)
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
_CODE = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_EXTERNAL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.IGNORECASE)
_HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*#*$", re.MULTILINE)


def relative_links(text: str) -> list[tuple[str, str]]:
    """(path, anchor) of a Markdown text's relative links and images, outside code ('' for none)."""
    prose = _CODE.sub("", _FENCE.sub("", text))
    targets = (m[1] for m in _LINK.finditer(prose))
    return [tuple(t.partition("#")[::2]) for t in targets if not _EXTERNAL.match(t)]


def anchors(text: str) -> set[str]:
    """The anchors GitHub gives a Markdown text's headings (lower case, punctuation dropped,
    spaces to hyphens, -1, -2, ... on repeats)."""
    seen: dict[str, int] = {}
    for heading in _HEADING.findall(_FENCE.sub("", text)):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        seen[slug] = seen.get(slug, -1) + 1
        if seen[slug]:
            seen[f"{slug}-{seen[slug]}"] = 0
    return set(seen)


def test_the_link_finder_skips_code_and_external_links_and_splits_anchors():
    text = "[a](x.md#part) ![b](img/c.png) [d](https://e.org/f) [g](#h) `[i](j.md)`\n"
    text += '```\n[k](l.md)\n```\n[m](../n.md) [p](q.md "title")\n'
    assert relative_links(text) == [
        ("x.md", "part"),
        ("img/c.png", ""),
        ("", "h"),
        ("../n.md", ""),
        ("q.md", ""),
    ]


def test_heading_anchors():
    text = "# The run (2026-12-15): `cpu`, 24,145 steps\n## Notes\n"
    text += "```\n# not a heading\n```\n## Notes\n"
    assert anchors(text) == {"the-run-2026-12-15-cpu-24145-steps", "notes", "notes-1"}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page):
    broken = []
    for path, anchor in relative_links(page.read_text()):
        target = page.parent / path if path else page
        if not target.exists():
            broken.append(path)
        elif anchor and target.suffix == ".md" and anchor not in anchors(target.read_text()):
            broken.append(f"{path}#{anchor}")
    assert not broken, f"{page.relative_to(ROOT)} links to missing paths or headings: {broken}"
