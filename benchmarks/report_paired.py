"""Paired runs: the same seeds with a switch on and off, from run folders made by ``tclflex run --out``.

    python benchmarks/report_paired.py OFF_DIR ON_DIR [--label NAME]

Prints one Markdown row per protocol found in both folders: per zone, the mean over the common seeds of
(score on - score off) with its standard deviation, and how many seeds improved (on < off: lower is better); then
the mean over the zones of each side. The folders are made with, for example,

    tclflex run --zone all --seeds 5 --forecaster oracle --config no_es --out RUNS/off
    tclflex run --zone all --seeds 5 --forecaster oracle --config paper_hindsight --out RUNS/on
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from tclflex.data.protocol import PROTOCOLS


def scores(folder: Path) -> dict[int, float]:
    return {int(p.parent.name.removeprefix("seed")): float(json.loads(p.read_text())["score"])
            for p in folder.glob("seed*/result.json")}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("off", type=Path)
    parser.add_argument("on", type=Path)
    parser.add_argument("--label", default="")
    args = parser.parse_args()
    print("| protocol | run | zone 1 | zone 2 | zone 3 | zone 4 | mean off | mean on |")
    print("|---|---|---|---|---|---|---|---|")
    for protocol in PROTOCOLS:
        cells, offs, ons = [], [], []
        for zone in (1, 2, 3, 4):
            off = scores(args.off / f"zone{zone}_{protocol}")
            on = scores(args.on / f"zone{zone}_{protocol}")
            common = sorted(set(off) & set(on))
            if not common:
                cells.append("-")
                continue
            diff = np.array([on[s] - off[s] for s in common])
            better = int((diff < 0).sum())
            cells.append(f"{diff.mean():+.2f} +- {diff.std():.2f} ({better}/{diff.size} better)")
            offs.append(np.mean([off[s] for s in common]))
            ons.append(np.mean([on[s] for s in common]))
        if len(offs) == 4:
            print(f"| {protocol} | {args.label or args.on.name} | {' | '.join(cells)} | {np.mean(offs):.2f} | "
                  f"{np.mean(ons):.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
