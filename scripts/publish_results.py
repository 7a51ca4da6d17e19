"""Publish a ``tclflex reproduce`` report as the docs' results page: OUT/report.md becomes docs/results.md (with a
header naming the run's command, commit and machine, which the report states) and OUT/figures/*.png the figures
it shows, under docs/figures/ (the figures of an earlier report are replaced).

    python scripts/publish_results.py OUT [--rows-from NOTE.md]

The page is the report as written, so the docs' tables are those of the run and cannot drift from its files.
``--rows-from`` appends a Markdown file (rows that the run did not make, each stamped with its own command,
commit and machine).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="a tclflex reproduce --out folder")
    parser.add_argument("--rows-from", type=Path, help="a Markdown file appended to the page")
    args = parser.parse_args()
    meta = json.loads((args.out / "results.json").read_text())["meta"]
    report = (args.out / "report.md").read_text()
    figures = sorted((args.out / "figures").glob("*.png"))
    target = DOCS / "figures"
    target.mkdir(exist_ok=True)
    for old in target.glob("*.png"):
        old.unlink()
    for figure in figures:
        shutil.copy2(figure, target / figure.name)
    title, _, body = report.partition("\n")
    header = (f"{title.replace('tclflex: reproducing', 'Results: reproducing')}\n\n"
              f"This page is the report of `{meta['command']}` (finished {meta['finished']}, commit "
              f"{meta.get('commit')}, {meta['machine']}), published by "
              "`python scripts/publish_results.py`.\n")  # fmt: skip
    extra = "\n" + args.rows_from.read_text() if args.rows_from else ""
    (DOCS / "results.md").write_text(header + body + extra)
    print(f"wrote {DOCS / 'results.md'} and {len(figures)} figures")


if __name__ == "__main__":
    main()
