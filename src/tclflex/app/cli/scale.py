"""``tclflex scale``: the scheme on a synthetic district's shards."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from tclflex.core.errors import ConfigError


def _cmd_scale(args: argparse.Namespace) -> int:
    from tclflex.aggregator.es import ESConfig
    from tclflex.data.protocol import parse_hours
    from tclflex.scale import synth
    from tclflex.scale.job import ScaleJob, run_job
    from tclflex.scale.shard import ScaleConfig

    district = synth.load(args.district)
    config = ScaleConfig(
        horizon_h=args.horizon, apportion=args.apportion, learn_parameters=args.learn_parameters,
        parameter_spread=args.parameter_spread, parameter_estimator=args.parameter_estimator,
        early_parameter_fits=args.early_parameter_fits,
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
        mpc_horizon_h=args.mpc_horizon,
        mpc_groups=args.mpc_groups,
        mpc_tank_hours=args.mpc_tank_hours,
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
        metavar="filter|mpc|module:Class",
        help="the paper's filter with a per-class Phi, the receding-horizon LP over the batteries pooled by class "
        "(mpc), or an aggregator of your own (default filter)",
    )
    sc.add_argument("--mpc-horizon", type=int, default=36, help="the mpc's window [h] (default 36)")
    sc.add_argument(
        "--mpc-groups",
        choices=["class-shift", "class", "building"],
        default="class-shift",
        help="the mpc pools the batteries of the buildings of one base building and shift (default), of one base "
        "building, or none",
    )
    sc.add_argument("--mpc-tank-hours", type=int, default=12,
                    help="the hours the mpc plans pool by pool, the rest pooled by slot (default 12)")  # fmt: skip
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
        "--parameter-estimator",
        choices=["adagrad", "least-squares"],
        default="adagrad",
        help="with --learn-parameters: an Adagrad step a day (the paper's) or least squares on each day's hours "
        "(default adagrad)",
    )
    sc.add_argument(
        "--early-parameter-fits",
        action="store_true",
        help="with --parameter-estimator least-squares: also fit at each hour's end of the first day",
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
