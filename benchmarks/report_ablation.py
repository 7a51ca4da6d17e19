"""The ablation table of the beyond-the-paper switches, from run folders made by ``tclflex run --out`` (or by
``tclflex reproduce``, under ``OUT/runs``).

    python benchmarks/report_ablation.py RUNS_DIR [NAME ...]

Prints, per protocol, one Markdown row per folder NAME under RUNS_DIR: mean +- std over the seeds found of the
score relative to the RBC (x 100) per zone, and the mean over zones. The folders are made with, for example,

    tclflex run --zone all --protocol test-split --seeds 5 --forecaster seq2seq --config configs/flexibility.toml \\
        --out RUNS_DIR/ours_flex_seq2seq
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from tclflex.data.protocol import PROTOCOLS

DEFAULT = ["perfect_foresight", "ours_oracle", "no_es_oracle", "ours_flex_oracle", "flex_no_es_oracle",
           "ours_seq2seq", "no_es_seq2seq", "ours_flex_seq2seq", "flex_no_es_seq2seq"]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path)
    parser.add_argument("names", nargs="*", default=DEFAULT)
    args = parser.parse_args()
    for protocol in PROTOCOLS:
        print(
            f"\n{protocol}\n\n| run | zone 1 | zone 2 | zone 3 | zone 4 | mean | seeds |\n|---|---|---|---|---|---|---|"
        )
        for name in args.names:
            cells, means, seeds = [], [], set()
            for zone in (1, 2, 3, 4):
                folder = args.runs / name / f"zone{zone}_{protocol}"
                scores = [json.loads(p.read_text())["score"] for p in sorted(folder.glob("seed*/result.json"))]
                if scores:
                    cells.append(f"{np.mean(scores):.2f} +- {np.std(scores):.2f}")
                    means.append(float(np.mean(scores)))
                    seeds.add(len(scores))
                else:
                    cells.append("-")
            mean = f"{np.mean(means):.2f}" if len(means) == 4 else "-"
            print(f"| {name} | {' | '.join(cells)} | {mean} | {','.join(map(str, sorted(seeds)))} |")


if __name__ == "__main__":
    main()
