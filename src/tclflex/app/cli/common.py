"""What the subcommands share: the district options, the table of scores, running passes."""

from __future__ import annotations

import argparse
import json
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tclflex.core import cost
from tclflex.core.errors import ConfigError
from tclflex.data import ZONES, DistrictData, load_folder, load_zone
from tclflex.data.protocol import PROTOCOLS
from tclflex.sim.evaluate import Evaluation, protocol_period

log = logging.getLogger("tclflex.app.cli")  # also when run as python -m tclflex.app.cli

_SHORT = {
    "ramping": "ramping",
    "1-load_factor": "1-load_f",
    "average_daily_peak": "daily_pk",
    "peak_demand": "peak",
    "net_electricity_consumption": "net_cons",
}


def _districts(args: argparse.Namespace) -> list[DistrictData]:
    if args.data is not None:
        return [load_folder(args.data)]
    zones = ZONES if args.zone == "all" else (int(args.zone),)
    return [load_zone(z) for z in zones]


def _trace_path(base: Path, zone: str, several: bool) -> Path:
    return base.with_name(f"{base.stem}_zone{zone}{base.suffix}") if several else base


def format_table(evaluations: Sequence[Evaluation], label: str) -> str:
    """A readable table: score and the five metrics relative to the RBC (x 100), one row per zone/protocol."""
    head = f"{'zone':<10} {'protocol':<11} {'hours':>5} {'policy':<14} {'score':>7}" + "".join(
        f" {_SHORT[m]:>9}" for m in cost.SCORE_METRICS
    )
    lines = [head, "-" * len(head)]
    for e in evaluations:
        lines.append(
            f"{e.zone:<10} {e.protocol:<11} {e.hours:>5} {label:<14} {e.score:>7.2f}"
            + "".join(f" {e.metrics[m]:>9.2f}" for m in cost.SCORE_METRICS)
        )
    lines.append("(relative to the RBC over the same hours, x 100: below 100 beats it)")
    return "\n".join(lines)


def _run_jobs(args: argparse.Namespace, config: Any, method: str, label: str) -> int:
    from tclflex.app import experiment

    if args.seeds < 1:
        raise ConfigError(f"--seeds must be at least 1, got {args.seeds}")
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, got {args.jobs}")
    if getattr(args, "rerun_stale", False) and not args.resume:
        raise ConfigError("--rerun-stale goes with --resume")
    zones = [args.data] if args.data is not None else (list(map(str, ZONES)) if args.zone == "all" else [args.zone])
    for zone in zones:  # fail early on bad data or hours, before any long work
        data = load_folder(zone) if args.data is not None else load_zone(int(zone))
        if args.hours is not None:
            protocol_period(data, args.protocol, args.hours)
    jobs = experiment.jobs_for(zones, [args.protocol], args.seeds, args.hours, method, args.trace_format)
    out = Path(args.out) if args.out else None
    rerun_stale = getattr(args, "rerun_stale", False)
    todo = experiment.prepare_out(out, config, jobs, args.resume, rerun_stale=rerun_stale) if out is not None else jobs

    if out is not None and len(todo) < len(jobs):
        log.info(f"resuming: {len(jobs) - len(todo)} of {len(jobs)} passes already done in {out}")
    workers = args.jobs if args.jobs is not None else min(len(todo), os.cpu_count() or 1)
    results = list(experiment.run_all(todo, config, out, n_workers=workers))
    if out is not None:
        results = experiment.load_results(out, jobs, config)
    order = {j: k for k, j in enumerate(jobs)}
    results.sort(key=lambda item: order[item[0]])
    rows = experiment.summarise(results)
    table = experiment.format_summary(rows, label)
    if out is not None:
        experiment.write_summary(out, rows, table)
    if args.json:
        print(json.dumps([r | {"seed": job.seed} for job, r in results for r in [_evaluate_keys(r)]], indent=2))
    else:
        print(table)
    return 0


def _evaluate_keys(result: dict[str, object]) -> dict[str, object]:
    return {k: result[k] for k in ("zone", "protocol", "hours", "score", "metrics", "raw")}


def _floats(option: str, text: str) -> tuple[float, ...]:
    """A comma-separated list of numbers, e.g. ``1,0,0``; a ConfigError naming ``option`` otherwise."""
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"{option} must be a comma-separated list of numbers, got {text!r}") from None


def _add_district_options(parser: argparse.ArgumentParser, default_zone: str) -> None:
    """Which district (a bundled zone, all four, or a folder), which protocol and which hours."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--zone", choices=[*map(str, ZONES), "all"], default=default_zone, help=f"default {default_zone}"
    )
    where.add_argument("--data", metavar="DIR", help="a district folder of your own (docs/tutorials/own-district.md)")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="full-year", help="default full-year")
    parser.add_argument("--hours", metavar="START:END", help="hours of the protocol's data (default: all but the last)")


def _add_pass_options(parser: argparse.ArgumentParser) -> None:
    """The options shared by the commands that run online passes over zones, protocols and seeds."""
    _add_district_options(parser, default_zone="1")
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds, 0..N-1 (default 5)")
    parser.add_argument("--out", metavar="DIR", help="write configuration, per-seed results and summaries here")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="finish the passes missing in --out (a pass of another run there is refused)",
    )
    parser.add_argument(
        "--rerun-stale",
        action="store_true",
        help="with --resume: move passes of another run (other hours, data, seed, configuration, "
        "version) aside to <pass>.stale and run them again",
    )
    parser.add_argument("--jobs", type=int, help="worker processes (default: one per core, at most one per pass)")
    parser.add_argument("--json", action="store_true", help="machine-readable output (one object per seed)")
    parser.add_argument("--trace-format", choices=["parquet", "csv"], default="parquet",
                        help="seed 0's per-hour trace in --out: trace.parquet (tclflex.app.files.read_trace reads "
                        "either) or trace.csv")  # fmt: skip
