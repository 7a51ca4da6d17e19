"""``tclflex forecast train|ensemble|boost|evaluate``: the forecasters and Table II."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from tclflex.app.cli.common import (
    _floats,
    log,
)
from tclflex.core.errors import ConfigError
from tclflex.data import ZONES
from tclflex.forecast.boosted import BoostConfig
from tclflex.forecast.targets import LOSSES, model_name

#: The training budget [min] on a district folder, and on the four zones (the shipped models': 25 a model).
DISTRICT_MINUTES, ZONES_MINUTES = 20.0, 50.0
#: Adam's step size when training starts from weights (fine-tuning), unless --learning-rate is given.
FINE_TUNE_LEARNING_RATE = 3e-4


def _zones(text: str) -> tuple[int, ...]:
    try:
        zones = tuple(int(z) for z in text.split(","))
    except ValueError:
        zones = ()
    if not zones or any(z not in ZONES for z in zones) or len(set(zones)) != len(zones):
        raise ConfigError(f"--zones must be distinct zones among {', '.join(map(str, ZONES))}, got {text!r}")
    return zones


def _cmd_forecast_train(args: argparse.Namespace) -> int:
    from tclflex.forecast.train import SOLAR_MODEL, TrainConfig
    from tclflex.forecast.weights import shipped_weights_dir
    from tclflex.forecast.workflow import train_forecasters

    out = Path(args.out)
    init = args.init or ("shipped" if args.data else "scratch")
    if args.init_from and args.init == "shipped":
        raise ConfigError("--init shipped and --init-from DIR name two starting points; give one")
    init_from = args.init_from or (str(shipped_weights_dir(model_name(args.loss))) if init == "shipped" else "")
    quick: dict[str, Any] = {"max_epochs": args.max_epochs} if args.max_epochs else {}
    if args.learning_rate is not None or init_from:
        quick["learning_rate"] = args.learning_rate if args.learning_rate is not None else FINE_TUNE_LEARNING_RATE
    load_only: dict[str, Any] = {"recurrent_dropout": args.load_dropout} if args.load_dropout is not None else {}
    if args.load_target_weights:
        load_only["target_weights"] = _floats("--load-target-weights", args.load_target_weights)
    months = TrainConfig().train_months
    if args.train_months:
        values = _floats("--train-months", args.train_months)
        if any(v != int(v) for v in values):
            raise ConfigError(f"--train-months must be whole months 1..12, got {args.train_months!r}")
        months = tuple(int(v) for v in values)
    default_minutes = DISTRICT_MINUTES if args.data else ZONES_MINUTES
    if args.data and args.zones:
        raise ConfigError("--data and --zones name two training sets; give one")
    config = TrainConfig(
        zones=_zones(args.zones) if args.zones else TrainConfig().zones,
        data=str(args.data or ""),
        train_months=months,
        max_minutes=args.max_minutes if args.max_minutes is not None else default_minutes,
        max_train_windows=args.max_windows,
        max_val_windows=args.max_windows,
        seed=args.seed,
        init_from=init_from,
        load={**quick, "loss": args.loss, **load_only},
        solar={**SOLAR_MODEL, **quick, "loss": args.loss},
    )
    metrics = train_forecasters(out, config)
    print((out / "table_ii.txt").read_text().rstrip())
    log.info(f"weights, configuration and metrics written to {out}")
    return 0 if metrics else 1


def _cmd_forecast_ensemble(args: argparse.Namespace) -> int:
    from tclflex.forecast.train import assemble_ensemble
    from tclflex.forecast.workflow import all_series, write_table_ii

    out = Path(args.out)
    name = assemble_ensemble([Path(m) for m in args.members], out)
    log.info(f"scoring the ensemble ({name}) on the even months")
    write_table_ii(out, name, all_series(ZONES), {"members": args.members})
    print((out / "table_ii.txt").read_text().rstrip())
    log.info(f"ensemble of {len(args.members)} weight folders written to {out}")
    return 0


def _cmd_forecast_boost(args: argparse.Namespace) -> int:
    from tclflex.forecast.boosted import train_boosted
    from tclflex.forecast.workflow import all_series, score_boosted

    out = Path(args.out)
    config = BoostConfig(
        learning_rate=args.learning_rate, num_leaves=args.leaves, max_rounds=args.max_rounds,
        max_minutes=args.max_minutes, origin_stride=args.origin_stride, threads=args.threads, seed=args.seed,
    )  # fmt: skip
    series = all_series(config.zones)
    model = train_boosted(series, config)
    model.save(out)
    log.info(f"scoring on the even months beside {out}")
    print(score_boosted(out, series))
    log.info(f"trees, configuration and Table II written to {out}")
    return 0


def _cmd_forecast_evaluate(args: argparse.Namespace) -> int:
    from tclflex.data import load_folder, load_zone
    from tclflex.forecast.boosted import MODEL_FILE, shipped_boosted_dir
    from tclflex.forecast.evaluation import format_table, models_in, score, shipped_models, table_ii_predictors
    from tclflex.forecast.learned import district_series

    weights = Path(args.weights) if args.weights else None
    models = models_in(weights) if weights is not None else shipped_models()
    shipped = shipped_boosted_dir()
    boosted = Path(args.boosted) if args.boosted else (shipped if (shipped / MODEL_FILE).is_file() else None)
    if args.data is not None and args.zones:
        raise ConfigError("--data and --zones name two districts to score on; give one")
    datasets = (
        [load_folder(args.data)] if args.data is not None else [load_zone(z) for z in _zones(args.zones or "1,2,3,4")]
    )
    # each district with its training months' statistics, scored on its held-out months
    series = [district_series(data, weights) for data in datasets]
    scores = score(series, table_ii_predictors(models, boosted))
    print(json.dumps(scores, indent=2) if args.json else format_table(scores))
    return 0


def add_parsers(sub: Any) -> None:
    """The parsers of this module\'s subcommands."""
    fc = sub.add_parser("forecast", help="train or score the seq2seq forecasters (Table II)")
    fc_sub = fc.add_subparsers(dest="forecast_command", required=True)
    tr = fc_sub.add_parser(
        "train",
        help="train the load and solar models on the odd months of the four zones, or of a district of your own",
        description="Train the seq2seq load and solar models (Adam, early-stopped on the last days of each training "
        "month) on the training months of the four zones, or with --data of a district folder (by default "
        "fine-tuning the shipped weights), within a wall-clock budget; score them on the held-out months (Table II) "
        "and write the weights with their configuration, the districts' fingerprints and the training months.",
    )
    tr.add_argument("--data", metavar="DIR", help="train on a district folder of the --data DIR layout")
    tr.add_argument("--zones", metavar="Z,Z,...", help="the bundled zones to train on (default 1,2,3,4)")
    tr.add_argument(
        "--init",
        choices=["shipped", "scratch"],
        help="start from the shipped weights of the same loss (fine-tuning; Adam's step 3e-4 unless --learning-rate) "
        "or from a random initialisation (default: shipped with --data, scratch on the zones)",
    )
    tr.add_argument("--train-months", metavar="M,M,...",
                    help="the months (1..12) that train; the others are held out (default 1,3,5,7,9,11)")  # fmt: skip
    tr.add_argument(
        "--out",
        metavar="DIR",
        default="weights",
        help="where to write the weights (default weights/ here; the package's own are never written)",
    )
    tr.add_argument("--max-minutes", type=float,
                    help=f"wall-clock budget of the whole training, both models (default {DISTRICT_MINUTES:g} with "
                    f"--data, {ZONES_MINUTES:g} on the zones)")  # fmt: skip
    tr.add_argument("--max-epochs", type=int, help="at most this many epochs (default: the paper's 50)")
    tr.add_argument("--max-windows", type=int, default=0,
                    help="train and validate on random subsets of this many windows (0: all)")  # fmt: skip
    tr.add_argument(
        "--seed", type=int, default=0, help="seeds torch (the initial weights, dropout) and the batch order"
    )
    tr.add_argument(
        "--loss",
        choices=list(LOSSES),
        default="mse",
        help="what training minimises: mse (the paper's) or mape (Table II's score; forecasts lean low)",
    )
    tr.add_argument("--learning-rate", type=float, help="Adam's step size (default: the paper's 1e-3)")
    tr.add_argument("--load-dropout", type=float, help="the load model's recurrent dropout (default: the paper's 0.75)")
    tr.add_argument(
        "--init-from", metavar="DIR", help="start from one weight set (load.pt, solar.pt; not an ensemble): fine-tuning"
    )
    tr.add_argument(
        "--load-target-weights",
        metavar="W,W,W",
        help="the load model's loss weight of total load, cooling and hot water (default 1,1,1; 1,0,0: total only)",
    )
    tr.set_defaults(func=_cmd_forecast_train)
    en = fc_sub.add_parser(
        "ensemble",
        help="combine trained weight sets into one model whose forecast is their mean (beyond the paper)",
        description="Copy the weight sets (folders written by `tclflex forecast train`, one loss) into OUT/member-<i>, "
        "score their mean on the even months (Table II) and write metrics.json and table_ii.txt beside them.",
    )
    en.add_argument("members", nargs="+", metavar="DIR", help="weight folders (load.pt, solar.pt), two or more")
    en.add_argument("--out", metavar="DIR", required=True, help="a new or empty folder")
    en.set_defaults(func=_cmd_forecast_ensemble)
    fe = fc_sub.add_parser("evaluate", help="Table II on the even months, with persistence and yesterday")
    fe.add_argument("--weights", metavar="DIR", help="weights to score (default: the package's own, both losses)")
    fe.add_argument(
        "--data",
        metavar="DIR",
        help="score on a district folder of your own, on its even months (default: the four zones)",
    )
    fe.add_argument("--zones", metavar="Z,Z,...", help="score on these bundled zones (default 1,2,3,4)")
    fe.add_argument("--json", action="store_true", help="per target: rmse and mape with mean and std")
    fe.add_argument(
        "--boosted",
        metavar="DIR",
        help="the boosted total-load model of the seq2seq-mape+lin+gbm row (default: the package's own)",
    )
    fe.set_defaults(func=_cmd_forecast_evaluate)
    bo = fc_sub.add_parser(
        "boost",
        help="train the gradient-boosted total-load model (beyond the paper) on the odd months",
        description="Fit LightGBM trees to the total load of the four zones' odd months for the MAPE (early-stopped "
        "on the last five days of each month), write them with their configuration, and score Table II's "
        "seq2seq-mape+lin+gbm row (seq2seq-mape's total load averaged with the trees') on the even months.",
    )  # fmt: skip
    boost = BoostConfig()  # the options' defaults are the configuration's
    bo.add_argument(
        "--out",
        metavar="DIR",
        default="weights/boosted",
        help="where to write the trees (default weights/boosted/ here; never the package's own)",
    )
    bo.add_argument("--learning-rate", type=float, default=boost.learning_rate,
                    help=f"LightGBM's shrinkage (default {boost.learning_rate})")  # fmt: skip
    bo.add_argument("--leaves", type=int, default=boost.num_leaves,
                    help=f"leaves per tree (default {boost.num_leaves})")  # fmt: skip
    bo.add_argument("--max-rounds", type=int, default=boost.max_rounds,
                    help=f"at most this many trees (default {boost.max_rounds})")  # fmt: skip
    bo.add_argument("--max-minutes", type=float, default=boost.max_minutes,
                    help=f"wall-clock budget of the fit (default {boost.max_minutes:g})")  # fmt: skip
    bo.add_argument("--origin-stride", type=int, default=boost.origin_stride,
                    help=f"train on every n-th origin (default {boost.origin_stride}: all)")  # fmt: skip
    bo.add_argument("--threads", type=int, default=boost.threads, help=f"LightGBM's threads (default {boost.threads})")
    bo.add_argument("--seed", type=int, default=boost.seed, help="LightGBM's random seed (bagging, feature fraction)")
    bo.set_defaults(func=_cmd_forecast_boost)
