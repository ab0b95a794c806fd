"""Every Python snippet of the README runs as written (each in a fresh namespace, in order)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from elsync import schemes

README = Path(__file__).parents[1] / "README.md"
SNIPPETS = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


@pytest.mark.parametrize("code", SNIPPETS, ids=[f"snippet-{i}" for i in range(len(SNIPPETS))])
def test_the_readme_snippet_runs(code, monkeypatch):
    monkeypatch.chdir(README.parent)
    try:
        exec(compile(code, str(README), "exec"), {"__name__": "readme"})
    finally:
        schemes.unregister("levant")  # (the custom-scheme snippet registers one)


def test_there_are_snippets_to_run():
    assert len(SNIPPETS) >= 6
