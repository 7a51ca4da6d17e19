"""MkDocs hooks: the reference pages generated from the code, so that they cannot drift from it.

``<!-- generated:cli -->`` becomes every command's ``--help`` (from ``tclflex.app.cli.build_parser``);
``<!-- generated:config -->`` becomes a table of every configuration key with its type, default and description
(from ``tclflex.scheme.config.RunConfig`` and its nested tables' docstrings).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from typing import Any, Literal, get_args, get_origin, get_type_hints


def _helps(parser: argparse.ArgumentParser, prefix: str) -> list[tuple[str, str]]:
    out = [(prefix, parser.format_help())]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                out += _helps(child, f"{prefix} {name}")
    return out


def cli_reference() -> str:
    import os

    from tclflex.app.cli import build_parser

    os.environ.setdefault("COLUMNS", "110")
    parts = []
    for command, text in _helps(build_parser(), "tclflex"):
        parts.append(f"## `{command}`\n\n```text\n{text.rstrip()}\n```\n")
    return "\n".join(parts)


def _attribute_docs(cls: type) -> dict[str, str]:
    doc = cls.__doc__ or ""
    if "Attributes:" not in doc:
        return {}
    block = doc.split("Attributes:", 1)[1]
    out: dict[str, str] = {}
    current: list[str] = []
    for line in block.splitlines():
        match = re.match(r"^\s{8}([\w, ]+):\s*(.*)$", line)
        if match:
            current = [n.strip() for n in match.group(1).split(",")]
            for name in current:
                out[name] = match.group(2).strip()
        elif line.strip() and current:
            for name in current:
                out[name] += " " + line.strip()
    return out


def _rows(cls: type, prefix: str) -> list[str]:
    hints = get_type_hints(cls)
    docs = _attribute_docs(cls)
    rows = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            rows += _rows(hint, f"{prefix}{f.name}.")  # type: ignore[arg-type]
            continue
        default: Any = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        if get_origin(hint) is Literal:
            kind = " or ".join(repr(c) for c in get_args(hint))
        else:
            kind = getattr(hint, "__name__", str(hint)).replace("typing.", "")
        text = docs.get(f.name, "").replace("``", "`").replace("|", "\\|")
        rows.append(f"| `{prefix}{f.name}` | `{kind}` | `{default!r}` | {text} |")
    return rows


def config_reference() -> str:
    from tclflex.scheme.config import RunConfig

    head = "| key | type | default | meaning |\n|---|---|---|---|"
    return head + "\n" + "\n".join(_rows(RunConfig, ""))


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    if "<!-- generated:cli -->" in markdown:
        markdown = markdown.replace("<!-- generated:cli -->", cli_reference())
    if "<!-- generated:config -->" in markdown:
        markdown = markdown.replace("<!-- generated:config -->", config_reference())
    return markdown
