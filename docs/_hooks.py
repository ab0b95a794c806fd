"""MkDocs hooks of the elsync site: the scenario reference generated from the schema, and the
docstrings' reST roles (``:class:`X```) shown as the code they name."""

from __future__ import annotations

import re

MARKER = "<!-- elsync:scenario-reference -->"


def on_page_markdown(markdown: str, page, config, files) -> str:
    if MARKER in markdown:
        from elsync.scenario.reference import reference

        markdown = markdown.replace(MARKER, reference())
    return markdown


def on_page_content(html: str, page, config, files) -> str:
    # mkdocstrings renders :class:`~a.B` as ":class:" before the code; keep the code, less the "~"
    html = re.sub(r":(?:py:)?(?:mod|class|func|meth|attr|data|exc|obj|const):(?=<code)", "", html)
    return re.sub(r"<code>~(?:[\w]+\.)*", "<code>", html)
