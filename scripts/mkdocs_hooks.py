"""MkDocs hook (``hooks:`` in mkdocs.yml): the errata citations of the docstrings become links.

The code cites the corrections to the thesis as "ERRATA E5", "ERRATA E1-E3" or "ERRATA,
dynamics"; on the rendered pages (the API reference above all) each such citation links to its
entry of the errata page, docs/errata.md, whose headings carry the same labels.
"""

from __future__ import annotations

import re

_NAMED = {"dynamics": "dynamics", "forward geometry": "forward-geometry",
          "notation": "notation"}
# a citation in running text, not inside a tag or a link already
_CITE = re.compile(r"ERRATA(?P<sep>,?\s+)(?P<label>E\d+|dynamics|forward\s+geometry|notation)"
                   r"|ERRATA(?=[\s).,;:])")  # upper case: the code's citations, not prose
_SKIP = re.compile(r"(<a\b.*?</a>|<code\b.*?</code>|<pre\b.*?</pre>|<[^>]+>)", re.S)


def _anchor(label: str | None) -> str:
    if label is None:
        return ""
    label = " ".join(label.lower().split())
    return "#" + _NAMED.get(label, label)


def link_citations(html: str, errata_url: str) -> str:
    """``html`` with every ERRATA citation outside tags, links and code linked to
    ``errata_url`` plus the entry's anchor."""

    def cite(m: re.Match) -> str:
        return f'<a href="{errata_url}{_anchor(m.group("label"))}">{m.group(0)}</a>'

    parts = _SKIP.split(html)
    for k in range(0, len(parts), 2):  # even parts are text between tags
        parts[k] = _CITE.sub(cite, parts[k])
    return "".join(parts)


def on_page_content(html, page, config, files):
    if page.file.src_uri == "errata.md":
        return html
    depth = page.url.count("/") if page.url else 0
    return link_citations(html, "../" * depth + "errata/")
