"""HTML building blocks of the report: one self-contained page, no scripts, no network.

Every function returns a string of HTML; text is escaped here, so callers pass plain text
(or HTML made by these functions, marked with `Html`).
"""

from __future__ import annotations

import html
from collections.abc import Iterable, Sequence

STYLE = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1250px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
h3 { margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.86em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.failed td { color: #a00; }
figure { display: inline-block; margin: 0.5em 1em 0.5em 0; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.8em; color: #555; max-width: 1200px; }
pre { background: #f7f7f7; padding: 0.6em; font-size: 0.8em; max-height: 30em; overflow: auto; }
.note { color: #555; font-size: 0.9em; }
"""


class Html(str):
    """A string that is already HTML (not escaped again)."""


def text(value: object) -> Html:
    """Escaped text, or `value` itself if it is already Html."""
    return value if isinstance(value, Html) else Html(html.escape(str(value)))


def tag(name: str, body: object = "", **attrs: object) -> Html:
    """`<name attrs>body</name>`; attribute `class_` is written `class`."""
    shown = "".join(
        f' {k.rstrip("_")}="{html.escape(str(v), quote=True)}"' for k, v in attrs.items()
    )
    return Html(f"<{name}{shown}>{text(body)}</{name}>")


def join(parts: Iterable[object]) -> Html:
    return Html("".join(text(p) for p in parts))


def table(headers: Sequence[str], rows: Iterable[Sequence[object]], classes=None) -> Html:
    """A table; numbers are right-aligned. `classes`: one CSS class per row, or None."""
    head = tag("tr", join(tag("th", h) for h in headers))
    body = []
    for i, row in enumerate(rows):
        cells = join(
            tag("td", c, class_="num") if isinstance(c, int | float) else tag("td", c) for c in row
        )
        cls = classes[i] if classes else ""
        body.append(tag("tr", cells, class_=cls) if cls else tag("tr", cells))
    return tag("table", join([tag("thead", head), tag("tbody", join(body))]))


def figure(src: str, caption: str, width: int | None = None) -> Html:
    """An image beside the page (relative path) with its caption."""
    attrs = {"src": src, "alt": caption}
    if width:
        attrs["width"] = width
    img = Html(
        "<img "
        + " ".join(f'{k}="{html.escape(str(v), quote=True)}"' for k, v in attrs.items())
        + ">"
    )
    return tag("figure", join([img, tag("figcaption", caption)]))


def details(summary: str, body: object) -> Html:
    return tag("details", join([tag("summary", summary), body]))


def link(href: str, body: object) -> Html:
    return tag("a", body, href=href)


def page(title: str, body: Iterable[object]) -> str:
    """The whole document."""
    head = join(
        [
            Html('<meta charset="utf-8">'),
            Html('<meta name="viewport" content="width=device-width, initial-scale=1">'),
            tag("title", title),
            tag("style", Html(STYLE)),
        ]
    )
    return "<!DOCTYPE html>\n" + tag(
        "html", join([tag("head", head), tag("body", join(body))]), lang="en"
    )
