"""The documentation cannot rot: the tutorials' and how-to pages' code blocks run, in order, in a fresh folder.

A block with a title (```` ```python title="flatten.py" ````) is a file the page asks you to write: it is written
first. A ``python`` block runs (the page's blocks share one namespace); each line of a ``bash`` block that starts
with ``tclflex`` runs through the command line and must succeed. ``mkdocs build --strict`` (in ``make docs``)
checks the links and the API reference.
"""

from __future__ import annotations

import os
import re
import shlex
import sys
from pathlib import Path

import pytest

from tclflex.app.cli import main

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAGES = [*sorted((DOCS / "tutorials").glob("*.md")), DOCS / "how-to" / "configurations.md"]
FENCE = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```", re.S | re.M)


def blocks(page: Path) -> list[tuple[str, str | None, str]]:
    """(language, title or None, code) of every fenced block of the page, in order."""
    out = []
    for language, info, code in FENCE.findall(page.read_text()):
        title = re.search(r'title="([^"]+)"', info)
        out.append((language, title.group(1) if title else None, code))
    return out


def test_every_page_has_code_to_run() -> None:
    assert len(PAGES) == 5
    for page in PAGES:
        assert any(lang in ("python", "bash") and title is None for lang, title, _ in blocks(page)), page


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.stem)
def test_the_pages_code_runs(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    found = blocks(page)
    for _, title, code in found:
        if title is not None:
            (tmp_path / title).write_text(code)
    namespace: dict[str, object] = {"__name__": f"docs_{page.stem}"}
    for language, title, code in found:
        if title is not None:
            continue
        if language == "python":
            exec(compile(code, f"{page.name}", "exec"), namespace)
        elif language == "bash":
            for line in code.splitlines():
                words = shlex.split(line, comments=True)
                if words and words[0] == "tclflex":
                    assert main(words[1:]) == 0, line
    sys.modules.pop("flatten", None)
    os.environ.pop("COLUMNS", None)


def test_every_command_has_an_example_that_parses_and_the_defaults_in_its_help() -> None:
    import argparse

    from tclflex.app.cli import EXAMPLES, build_parser

    def leaves(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            return [parser]
        return [leaf for a in subs for child in a.choices.values() for leaf in leaves(child)]

    parser = build_parser()
    found = leaves(parser)
    assert {p.prog.removeprefix("tclflex ").strip() for p in found} == set(EXAMPLES)
    for leaf in found:
        text = leaf.format_help()
        assert "example:\n  tclflex " in text, leaf.prog
        if any(a.default not in (None, False, argparse.SUPPRESS) for a in leaf._actions if a.option_strings):
            assert "(default" in text or "default " in text, leaf.prog
        parser.parse_args(shlex.split(EXAMPLES[leaf.prog.removeprefix("tclflex ").strip()])[1:])
