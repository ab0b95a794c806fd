"""Every code block of the README and of the docs site runs as written (Sybil), so that the tour
cannot go stale: the Python blocks of a page in order, each in a fresh namespace; of the shell
blocks, every ``elsync`` command is parsed by the program itself (its subcommand, options and
values, without running it), every ``make`` target exists in the Makefile and every script
named exists. And every README section a docs page includes is marked in the README."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from sybil import Sybil
from sybil.parsers.markdown import CodeBlockParser, PythonCodeBlockParser

from elsync import schemes

ROOT = Path(__file__).parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _commands(text: str) -> list[str]:
    """The command lines of a shell block: comments dropped, continued lines joined."""
    text = re.sub(r"\\\n\s*", " ", text)
    lines = [line.split(" #")[0] for line in text.splitlines() if line.strip() and not line.startswith("#")]
    return [c.strip() for line in lines for c in re.split(r"\s(?:&&|&|;|\|)\s", f" {line} ") if c.strip()]


def check_shell(example) -> str | None:
    from elsync.cli import click_app

    for line in _commands(example.parsed):
        words = shlex.split(line)
        if words[0] in (".venv/bin/elsync", "elsync"):
            args = words[1:]
            at = next((i for i, w in enumerate(args) if not w.startswith("-")), len(args))  # the subcommand
            try:  # (resilient: no help for a bare `elsync`; its subcommand's context is strict)
                with click_app.make_context("elsync", args[:at], resilient_parsing=not args[:at]) as ctx:
                    if at < len(args):
                        command = click_app.get_command(ctx, args[at])
                        if command is None:
                            return f"{line!r}: no command {args[at]!r}"
                        command.make_context(args[at], args[at + 1 :], parent=ctx)
            except Exception as exc:  # noqa: BLE001 - click's, or the copy typer ships of it
                if type(exc).__name__ in ("Exit", "NoArgsIsHelpError"):
                    continue  # --help, --version: they print and stop
                if hasattr(exc, "format_message"):
                    return f"{line!r}: {exc.format_message()}"
                raise
        elif words[0] == "make":
            targets = set(re.findall(r"^([a-z][\w.-]*):", (ROOT / "Makefile").read_text(), re.M))
            missing = [w for w in words[1:] if "=" not in w and not w.startswith("-") and w not in targets]
            if missing:
                return f"{line!r}: no make target {', '.join(missing)}"
        elif re.match(r"(\.venv/bin/)?python3?$", words[0]) and len(words) > 1 and words[1].endswith(".py"):
            if not (ROOT / words[1]).is_file():
                return f"{line!r}: no script {words[1]}"
    return None


SYBIL = Sybil(parsers=[PythonCodeBlockParser(), CodeBlockParser(language="sh", evaluator=check_shell)])


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PAGES])
def test_the_page_s_code_runs_as_written(page, monkeypatch):
    monkeypatch.chdir(ROOT)
    document = SYBIL.parse(page)
    try:
        for example in document:
            document.namespace.clear()  # (each block runs as written: on its own)
            example.evaluate()
    finally:
        schemes.unregister("levant")  # (the custom-scheme snippet registers one)


def test_there_is_code_to_run_and_every_included_section_is_marked():
    kinds = [e.region.evaluator is check_shell for page in PAGES for e in SYBIL.parse(page)]
    assert kinds.count(False) >= 9 and kinds.count(True) >= 7, kinds  # Python blocks, shell blocks
    readme = (ROOT / "README.md").read_text()
    for page in PAGES[1:]:
        for name in re.findall(r'--8<-- "README\.md:([\w-]+)"', page.read_text()):
            assert f"[start:{name}]" in readme and f"[end:{name}]" in readme, (page.name, name)


def test_a_stale_command_is_caught():
    class Block:
        parsed = "elsync run paper/nominal --no-such-option 3\n"

    assert "No such option" in check_shell(Block())
    Block.parsed = "make nothing-of-the-kind\n"
    assert "no make target nothing-of-the-kind" in check_shell(Block())
    Block.parsed = "elsync run paper/nominal --scheme dynamic \\\n    --seed 0   # a comment\n"
    assert check_shell(Block()) is None


def test_the_cli_reference_has_every_command_and_option():
    """The site's command-line page, built from the program: every command, and every option
    each command's --help names (mkdocs-click had dropped them all: typer ships its own click)."""
    import importlib.util

    from elsync.cli import click_app

    spec = importlib.util.spec_from_file_location("hooks", ROOT / "docs" / "_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    page = hooks.cli_reference()
    ctx = click_app.make_context("elsync", [], resilient_parsing=True)
    for name in click_app.list_commands(ctx):
        part = page.split(f"## `elsync {name}`")[1].split("\n## ")[0]
        for p in click_app.get_command(ctx, name).params:
            if p.param_type_name == "option" and not p.hidden:
                assert f"`{p.opts[0]}" in part, (name, p.opts)
    assert "| `--scheme SCHEME` |" in page and "runs/&lt;id&gt;/failed.json" in page  # (an HTML tag no more)
