"""``tclflex data synth`` and ``tclflex scale``: synthetic districts and the scheme on shards."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from tclflex.app.cli.common import (
    log,
)
from tclflex.core.errors import ConfigError


def _cmd_data_synth(args: argparse.Namespace) -> int:
    from tclflex.scale import synth

    try:
        zones = tuple(int(z) for z in args.zones.split(","))
    except ValueError:
        raise ConfigError(f"--zones must be a comma-separated list of zones, got {args.zones!r}") from None
    if args.export_csv and args.buildings > 200:
        raise ConfigError("--export-csv is for small districts (at most 200 buildings)")

    from tclflex.core.progress import progress_bar

    with progress_bar(8760, "h", "sizing devices") as bar:
        shown = [0]

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - shown[0])
            shown[0] = done
            if done == total or done % (24 * 30 * 3) < 24 * 7:
                log.info(f"sizing devices: hour {done}/{total}")

        district = synth.generate(args.buildings, args.seed, zones, progress=progress)
    out = synth.save(district, args.out)
    print(f"wrote {out / synth.SPEC_FILE} and {out / synth.META_FILE}: {json.dumps(district.summary())}")
    if args.export_csv:
        for folder in synth.export_csv(district, args.export_csv):
            print(f"wrote {folder} (the --data DIR layout)")
    return 0


def _cmd_scale(args: argparse.Namespace) -> int:
    from tclflex.aggregator.es import ESConfig
    from tclflex.data.protocol import parse_hours
    from tclflex.scale import synth
    from tclflex.scale.job import ScaleJob, run_job
    from tclflex.scale.shard import ScaleConfig

    district = synth.load(args.district)
    config = ScaleConfig(
        horizon_h=args.horizon, apportion=args.apportion, learn_parameters=args.learn_parameters,
        parameter_spread=args.parameter_spread,
    )  # fmt: skip
    job = ScaleJob(
        backend=args.backend,
        shards=args.shards,
        threads_per_worker=args.threads_per_worker,
        ray_address=args.ray_address,
        hours=parse_hours(args.hours, district.n_hours),
        es_generations=args.es_generations,
        es_online=args.es_online,
        aggregator=args.aggregator,
        es_days=args.es_days,
        es=ESConfig(learning_rate=args.es_learning_rate, sigma=args.es_sigma, population=args.es_population,
                    antithetic=args.es_population % 2 == 0),
        seed=args.seed,
    )  # fmt: skip
    if args.es_generations < 0 or args.es_days < 1:
        raise ConfigError("--es-generations must be >= 0 and --es-days >= 1")
    result = run_job(district, config, job, Path(args.out) if args.out else None)
    if args.json:
        print(json.dumps(result))
    else:
        sec = result["seconds_per_step"]
        print(f"{result['n_buildings']} buildings, hours {job.hours.start}:{job.hours.stop}, {args.backend} x "
              f"{args.shards}: score {result['score']:.2f} (relative to the RBC x 100); "
              + ", ".join(f"{m} {v:.2f}" for m, v in result["metrics"].items()))  # fmt: skip
        print("seconds per hourly step: " + ", ".join(f"{k} {v:.4f}" for k, v in sec.items()))
    return 0


def add_parsers(sub: Any) -> None:
    """The parsers of this module\'s subcommands."""
    data = sub.add_parser("data", help="make datasets: synthetic districts of many buildings")
    data_sub = data.add_subparsers(dest="data_command", required=True)
    sy = data_sub.add_parser(
        "synth",
        help="a synthetic district of N buildings made from the 36 real ones, reproducible from a seed",
        description="Draw N buildings from the bundled zones' 36 (scaled, shifted and perturbed loads, varied tanks "
        "and PV), size their devices on the year and store them compactly (the base series once plus a few numbers "
        "per building) in --out, for tclflex scale.",
    )
    sy.add_argument("--buildings", type=int, required=True, help="N, the number of buildings")
    sy.add_argument("--seed", type=int, default=0, help="default 0")
    sy.add_argument("--zones", default="1,2,3,4", help="the base buildings' zones (default 1,2,3,4)")
    sy.add_argument("--out", metavar="DIR", required=True, help="where to write district.npz and district.json")
    sy.add_argument("--export-csv", metavar="DIR",
                    help="also write the --data DIR layout, one folder per zone (small N only)")  # fmt: skip
    sy.set_defaults(func=_cmd_data_synth)

    sc = sub.add_parser(
        "scale",
        help="the control scheme on a synthetic district, the building layer in shards on a backend",
        description="Run the closed loop (the aggregator, the buildings' QPs with oracle forecasts, their parameter "
        "learning if asked for) over a synthetic district whose buildings are split into shards, in this process, in "
        "worker processes or as Ray actors; optionally train the aggregator first with ES generations on "
        "training-month days, or online during the pass.",
    )
    sc.add_argument("--district", metavar="DIR", required=True, help="a folder written by tclflex data synth")
    sc.add_argument("--backend", choices=["local", "processes", "ray"], default="local", help="default local")
    sc.add_argument("--shards", type=int, default=1, help="number of shards (default 1)")
    sc.add_argument("--threads-per-worker", type=int, default=1,
                    help="numba threads of each worker process or actor (default 1)")  # fmt: skip
    sc.add_argument("--ray-address", help="an existing Ray cluster (default: start a local one)")
    sc.add_argument("--hours", default=":-1", metavar="START:END", help="default all but the last hour")
    sc.add_argument("--apportion", choices=["fixed", "flexibility"], default="fixed", help="default fixed")
    sc.add_argument("--horizon", type=int, default=12, help="T [h] (default 12)")
    sc.add_argument(
        "--aggregator",
        default="filter",
        metavar="filter|module:Class",
        help="the paper's filter with a per-class Phi, or an aggregator of your own (default filter)",
    )
    sc.add_argument(
        "--learn-parameters",
        action="store_true",
        help="the buildings learn their models by prediction error (default: they know the truth)",
    )
    sc.add_argument(
        "--parameter-spread",
        type=float,
        default=0.0,
        help="initial models = truth x Uniform(1 - s, 1 + s), drawn from --seed (default 0)",
    )
    sc.add_argument(
        "--es-online",
        action="store_true",
        help="the paper's online ES during the pass (a perturbation a day; default off)",
    )
    sc.add_argument("--es-generations", type=int, default=0, help="offline ES generations first (default 0)")
    sc.add_argument("--es-population", type=int, default=8, help="perturbations per generation (default 8)")
    sc.add_argument("--es-days", type=int, default=1, help="days of a training month per generation (default 1)")
    sc.add_argument("--es-sigma", type=float, default=0.001, help="default 0.001")
    sc.add_argument("--es-learning-rate", type=float, default=0.001, help="default 0.001")
    sc.add_argument("--seed", type=int, default=0, help="the ES's and the initial models' seed (default 0)")
    sc.add_argument("--out", metavar="DIR", help="write result.json, net.csv (and es.csv) here")
    sc.add_argument("--json", action="store_true", help="print result.json's object")
    sc.set_defaults(func=_cmd_scale)
