"""Every relative link and image in the README and docs points at a file or folder that exists."""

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
_EXTERNAL = re.compile(r"^([a-z][a-z0-9+.-]*:|#)", re.IGNORECASE)


def relative_links(text: str) -> list[str]:
    """The targets of a Markdown text's relative links and images, outside code, without anchors."""
    prose = _CODE.sub("", _FENCE.sub("", text))
    targets = (m[1] for m in _LINK.finditer(prose))
    return [t.split("#", 1)[0] for t in targets if not _EXTERNAL.match(t)]


def test_the_link_finder_skips_code_external_links_and_anchors():
    text = "[a](x.md#part) ![b](img/c.png) [d](https://e.org/f) [g](#h) `[i](j.md)`\n"
    text += '```\n[k](l.md)\n```\n[m](../n.md) [p](q.md "title")\n'
    assert relative_links(text) == ["x.md", "img/c.png", "../n.md", "q.md"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page):
    missing = [t for t in relative_links(page.read_text()) if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to missing paths: {missing}"
