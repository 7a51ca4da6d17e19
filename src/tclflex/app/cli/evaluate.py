"""``tclflex evaluate`` and ``tclflex oracle``: score actions, a baseline or the perfect-foresight plan."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from tclflex.app.cli.common import (
    _add_district_options,
    _districts,
    _trace_path,
    format_table,
    log,
)
from tclflex.app.files import read_actions_csv, write_trace
from tclflex.data import ZONES
from tclflex.data.protocol import PROTOCOLS
from tclflex.sim import District, Trajectory
from tclflex.sim.evaluate import POLICIES, Evaluation, evaluate_actions, policy_actions, protocol_period


def _cmd_evaluate(args: argparse.Namespace) -> int:
    runs: list[tuple[Evaluation, District, Trajectory]] = []
    warnings: list[str] = []
    out_of_range: dict[str, int] = {}
    for data in _districts(args):
        district, hours = protocol_period(data, args.protocol, args.hours)
        if args.actions is not None:
            actions, notes = read_actions_csv(args.actions, district, hours.stop - hours.start)
            warnings += notes
            outside = int((np.abs(actions) > district.action_bound[None] * (1 + 1e-6))[:, district.has_tank].sum())
            out_of_range[district.name] = outside
            if outside:
                warnings.append(f"zone {district.name}: {outside} actions outside the release's action bounds "
                                "(min(1, 1/capacity ratio)); the simulator clips what the tanks can take")  # fmt: skip
        else:
            actions = policy_actions(district, args.policy, hours)
        evaluation, trajectory = evaluate_actions(
            district, actions, hours, protocol=args.protocol, record=args.trace_out is not None
        )
        runs.append((evaluation, district, trajectory))
    for note in dict.fromkeys(warnings):
        log.warning(note)
    if args.trace_out is not None:
        for evaluation, district, trajectory in runs:
            write_trace(_trace_path(Path(args.trace_out), evaluation.zone, len(runs) > 1), district, trajectory)
    evaluations = [r[0] for r in runs]
    if args.json:
        extra = [{"actions_out_of_range": out_of_range[e.zone]} if e.zone in out_of_range else {} for e in evaluations]
        print(json.dumps([e.to_json() | x for e, x in zip(evaluations, extra, strict=True)], indent=2))
    else:
        label = Path(args.actions).name if args.actions is not None else args.policy
        print(format_table(evaluations, label))
    return 0


def _cmd_oracle(args: argparse.Namespace) -> int:
    from tclflex.app.files import write_actions_csv
    from tclflex.baselines.oracle import perfect_foresight
    from tclflex.core.io import write_atomic

    runs = [protocol_period(data, args.protocol, args.hours) for data in _districts(args)]  # all checked first
    plans = []
    for district, hours in runs:
        plan = perfect_foresight(district, hours, protocol=args.protocol)
        log.info(f"zone {district.name}: LP solved in {plan.seconds:.1f} s, score after each solve "
              f"{', '.join(f'{v:.3f}' for v in plan.iteration_scores)}; replay matches the plan to "
              f"{plan.replay_gap_kwh:.1e} kWh")  # fmt: skip
        if args.out is not None:
            folder = Path(args.out) / f"zone{district.name}_{args.protocol}"
            folder.mkdir(parents=True, exist_ok=True)
            write_actions_csv(folder / "actions.csv", district, plan.actions)
            write_atomic(folder / "result.json", json.dumps(plan.to_json(), indent=2))
        plans.append(plan)
    evaluations = [p.evaluation for p in plans]
    if args.json:
        print(json.dumps([e.to_json() for e in evaluations], indent=2))
    else:
        print(format_table(evaluations, "perfect fore."))
    return 0


def add_parsers(sub: Any) -> None:
    """The parsers of this module\'s subcommands."""
    ev = sub.add_parser(
        "evaluate",
        help="score a baseline policy or an actions CSV on a district",
        description="Simulate a district under a baseline policy or given actions and print the 2020 cost "
        "relative to the RBC over the same hours.",
    )
    where = ev.add_mutually_exclusive_group()
    where.add_argument(
        "--zone",
        choices=[*map(str, ZONES), "all"],
        default="all",
        help="a bundled 2020 climate zone, or all four (default all)",
    )
    where.add_argument("--data", metavar="DIR", help="a district folder of your own (docs/tutorials/own-district.md)")
    what = ev.add_mutually_exclusive_group()
    what.add_argument("--policy", choices=POLICIES, default="none", help="a baseline policy (default none)")
    what.add_argument("--actions", metavar="FILE.csv", help="actions, one row per simulated hour")
    ev.add_argument("--protocol", choices=PROTOCOLS, default="full-year", help="default full-year")
    ev.add_argument(
        "--hours",
        metavar="START:END",
        help="hours of the protocol's data to simulate, end excluded (default: all but the last)",
    )
    ev.add_argument(
        "--trace-out",
        metavar="FILE",
        help="write the hourly trace (one file per zone): Parquet for FILE.parquet, else CSV",
    )
    ev.add_argument("--json", action="store_true", help="machine-readable output")
    ev.set_defaults(func=_cmd_evaluate)

    orc = sub.add_parser(
        "oracle",
        help="the perfect-foresight optimum of the district cost (a linear program), replayed and scored",
        description="Solve the perfect-foresight LP over every tank's hourly energy balance (HiGHS), replay its plan "
        "through the simulator and print the score relative to the RBC (a bound for every online controller).",
    )
    _add_district_options(orc, default_zone="all")
    orc.add_argument("--out", metavar="DIR", help="write each zone's actions.csv and result.json here")
    orc.add_argument("--json", action="store_true", help="the objects of tclflex evaluate --json")
    orc.set_defaults(func=_cmd_oracle)
