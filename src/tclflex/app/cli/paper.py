"""``tclflex reproduce``: every method of Table III and the report."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from tclflex.app.reproduce import reproduce

    default = "results/reproduce-quick" if args.quick else "results/reproduce"
    out = Path(args.out) if args.out else Path(default)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
    results = reproduce(out, quick=args.quick, workers=args.jobs, report_only=args.report_only, methods=methods,
                        data=args.data, weights=args.weights or "")  # fmt: skip
    from tclflex.app.report import table_iii_rows

    for protocol in results["meta"]["protocols"]:
        header, rows = table_iii_rows(results, protocol)
        print(f"Table III, {protocol}" + (f" (hours {results['meta']['hours']})" if results["meta"]["hours"] else ""))
        widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
        for r in [header, *rows]:
            cells = [c.ljust(w) if k == 0 else c.rjust(w) for k, (c, w) in enumerate(zip(r, widths, strict=True))]
            print("  ".join(cells))
    print(f"report: {out / 'report.md'} and {out / 'report.html'}")
    return 0


def add_parsers(sub: Any) -> None:
    """The parsers of this module\'s subcommands."""
    rp = sub.add_parser(
        "reproduce",
        help="run every method of Table III and write the report (Tables II and III, Figure 4, plots)",
        description="Run the perfect-foresight LP, no storage, the RBC, ours (oracle and learned forecasts; the "
        "paper's and with the flexibility apportioning), TD3 and PPO on the four zones, both protocols, 5 seeds "
        "(finished passes in --out are reused), then write report.md, report.html, CSV, JSON and PNG figures to "
        "--out.",
    )
    rp.add_argument("--quick", action="store_true",
                    help="zone 1, one seed, two summer weeks, no TD3 (a smoke run of a few minutes)")  # fmt: skip
    rp.add_argument("--out", metavar="DIR", help="default results/reproduce (results/reproduce-quick with --quick)")
    rp.add_argument("--jobs", type=int, help="worker processes (default: one per core)")
    rp.add_argument("--report-only", action="store_true",
                    help="run nothing: write the report from the passes already in --out")  # fmt: skip
    rp.add_argument(
        "--data",
        metavar="DIR",
        help="a district folder of your own instead of the four zones (--quick: its first two weeks)",
    )
    rp.add_argument(
        "--weights",
        metavar="DIR",
        help="the learned forecasters' weights (tclflex forecast train --out) instead of the shipped ones",
    )
    rp.add_argument("--methods", metavar="NAME,...",
                    help="run only these methods (e.g. rbc,ours_oracle); the others' passes already in --out are "
                    "reported as they are (the names: the method column of table_iii.csv)")  # fmt: skip
    rp.set_defaults(func=_cmd_reproduce)
