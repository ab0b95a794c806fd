"""MkDocs hooks of the elsync site: the scenario reference generated from the schema, the
command-line reference from the program (click's own help records; mkdocs-click does not see
the options of typer's own copy of click), and the docstrings' reST roles (``:class:`X```) shown
as the code they name."""

from __future__ import annotations

import re

MARKER = "<!-- elsync:scenario-reference -->"


def on_page_markdown(markdown: str, page, config, files) -> str:
    if MARKER in markdown:
        from elsync.scenario.reference import reference

        markdown = markdown.replace(MARKER, reference())
    if CLI_MARKER in markdown:
        markdown = markdown.replace(CLI_MARKER, cli_reference())
    return markdown


def on_page_content(html: str, page, config, files) -> str:
    # mkdocstrings renders :class:`~a.B` as ":class:" before the code; keep the code, less the "~"
    html = re.sub(r":(?:py:)?(?:mod|class|func|meth|attr|data|exc|obj|const):(?=<code)", "", html)
    return re.sub(r"<code>~(?:\w+\.)+", "<code>", html)  # (a dotted name's path; not ~/.cache)


CLI_MARKER = "<!-- elsync:cli-reference -->"


def cli_reference() -> str:
    """Every command of the program with its help, usage, arguments and options, read from the
    program itself (click's own help records: what ``--help`` prints)."""
    import html

    from elsync.cli import click_app

    def text(value) -> str:  # (as Markdown reads it: no HTML, no reference links in "[default: 1]")
        return html.escape(str(value or ""), quote=False).replace("[", "\\[").replace("]", "\\]")

    def cell(value) -> str:
        return text(" ".join(str(value or "").split())).replace("|", "\\|")

    def section(title: str, cmd, ctx) -> str:
        lines = [f"## `{title}`", "", text(cmd.help), "",
                 "```", cmd.get_usage(ctx), "```", "", "| argument or option | what |", "|---|---|"]
        for p in cmd.params:
            record = p.get_help_record(ctx) if p.param_type_name == "option" else None
            if record is not None:
                lines.append(f"| `{cell(record[0])}` | {cell(record[1])} |")
            elif p.param_type_name == "argument":
                shown = p.metavar or (p.name or "").upper()
                lines.append(f"| `{cell(shown)}` | {cell(getattr(p, 'help', ''))}"
                             f"{' (required)' if p.required else ''} |")
        return "\n".join(lines) + "\n"

    top = click_app.make_context("elsync", [], resilient_parsing=True)
    out = [section("elsync", click_app, top)]
    for name in sorted(click_app.list_commands(top)):
        cmd = click_app.get_command(top, name)
        out.append(section(f"elsync {name}", cmd, cmd.make_context(name, [], parent=top, resilient_parsing=True)))
    return "\n".join(out)
