"""The forecast commands' work: train the seq2seq models and score them (Table II), score the boosted trees."""

from __future__ import annotations

import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

from tclflex.core.errors import ConfigError
from tclflex.data import load_zone
from tclflex.forecast.boosted import BoostedTotalLoad
from tclflex.forecast.evaluation import format_table, score, table_ii_predictors
from tclflex.forecast.features import LOAD_TARGETS, ZoneSeries, training_mask, zone_series
from tclflex.forecast.targets import model_name
from tclflex.forecast.train import (
    Normaliser,
    TrainConfig,
    fit_model,
    load_weights,
    save_weights,
    target_weights,
)
from tclflex.forecast.weights import one_weight_set

log = logging.getLogger(__name__)


def write_table_ii(out_dir: Path, name: str, series: list[ZoneSeries], about: dict[str, Any]) -> dict[str, Any]:
    """Score the model in ``out_dir`` (Table II's rows for ``name``, on the even months of ``series``) and write
    metrics.json (``about`` and the scores) and table_ii.txt beside its weights."""
    scores = score(series, table_ii_predictors({name: out_dir}))
    metrics = {**about, "scores": scores}
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out_dir / "table_ii.txt").write_text(format_table(scores) + "\n")
    return metrics


def all_series(zones: tuple[int, ...]) -> list[ZoneSeries]:
    return [zone_series(load_zone(z), z - 1) for z in zones]


def training_series(config: TrainConfig) -> tuple[list[ZoneSeries], list[dict[str, Any]]]:
    """The series a training reads (the district folder ``config.data``, else the bundled ``config.zones``), each
    with its training months, and a record of each district: name, fingerprint, buildings, hours, months."""
    from tclflex.data import data_fingerprint, load_folder
    from tclflex.forecast.learned import zone_index

    months = tuple(config.train_months)
    if not months or any(m not in range(1, 13) for m in months) or len(set(months)) != len(months):
        raise ConfigError(f"training months must be distinct months in 1..12, got {list(months)}")
    if len(months) == 12:
        raise ConfigError("training months: leave at least one month out (the held-out period scores the models)")
    datasets = [load_folder(config.data)] if config.data else [load_zone(z) for z in config.zones]
    for d in datasets:
        mask = training_mask(d, months)
        if not mask.any() or mask.all():
            where = "in" if not mask.any() else "outside"
            raise ConfigError(f"district {d.name}: its data has no hours {where} the training months "
                              f"{list(months)}")  # fmt: skip
    init = Path(config.init_from) if config.init_from else None
    indices = [zone_index(d, one_weight_set(init) if init is not None else None) for d in datasets]
    series = [zone_series(d, k, train_months=months) for d, k in zip(datasets, indices, strict=True)]
    about = [{"name": d.name, "fingerprint": data_fingerprint(d), "buildings": d.n_buildings, "hours": d.n_hours,
              "train_months": list(months), "zone_index": k, "bundled": not config.data}
             for d, k in zip(datasets, indices, strict=True)]  # fmt: skip
    return series, about


def train_forecasters(out_dir: Path, config: TrainConfig) -> dict[str, Any]:
    """Train the load and solar models on the training months of the zones or of a district folder (from
    ``config.init_from``'s weights, with their normaliser, when given: fine-tuning), score them on the held-out
    months (Table II), write weights and metrics (with the data's fingerprint and the training months)."""
    import time

    import torch

    from tclflex.forecast.seq2seq import ModelConfig

    t0 = time.perf_counter()
    deadline = t0 + 60 * config.max_minutes
    torch.set_num_threads(config.threads)
    series, districts = training_series(config)
    load_config = ModelConfig(**config.load)
    plan = [("solar", ModelConfig(**config.solar)), ("load", load_config)]
    init_states: dict[str, Any] = {}
    start_dir = one_weight_set(Path(config.init_from)) if config.init_from else None
    norm = None
    for kind, model_config in plan:  # every setting and starting point checked before any training
        target_weights(model_config, len(LOAD_TARGETS) if kind == "load" else 1)
        if start_dir is not None:
            path = start_dir / f"{kind}.pt"
            init_model, init_config, init_norm, _ = load_weights(path)
            architecture = ("hidden", "attention", "lookback_h", "horizon_h")
            if (norm is not None and init_norm != norm) or any(
                getattr(init_config, a) != getattr(model_config, a) for a in architecture
            ):
                raise ConfigError(f"{path}: not this training's architecture or normaliser; cannot start from it")
            norm = init_norm  # a fine-tuned model sees its inputs scaled as it learned them
            init_states[kind] = init_model.state_dict()
    norm = norm if norm is not None else Normaliser.fit(series)
    out_dir.mkdir(parents=True, exist_ok=True)
    infos = {}
    for kind, model_config in plan:
        start = f"from {config.init_from}" if config.init_from else "from scratch"
        log.info(f"training the {kind} model ({model_config.hidden} hidden units, {model_config.loss} loss, {start})")
        now = time.perf_counter()
        until = now + (deadline - now) / 4 if kind == "solar" else deadline  # the solar model: a quarter at most
        model, info = fit_model(kind, series, norm, model_config, config, init_states.get(kind), deadline_s=until)
        save_weights(out_dir / f"{kind}.pt", kind, model, model_config, norm, info | {"districts": districts})
        infos[kind] = info
    log.info(f"training took {(time.perf_counter() - t0) / 60:.1f} min; scoring on the held-out months")
    about = {"config": asdict(config), "districts": districts, "training": infos,
             "minutes": (time.perf_counter() - t0) / 60}  # fmt: skip
    return write_table_ii(out_dir, model_name(load_config.loss), series, about)


def score_boosted(folder: Path, series: list[ZoneSeries], seq2seq_mape: Path | None = None) -> str:
    """Table II's ``seq2seq-mape+lin`` and ``seq2seq-mape+lin+gbm`` rows (the shipped ``seq2seq-mape`` weights,
    or ``seq2seq_mape``) with the trees in ``folder``, and the trees' total load alone, on the even months of
    ``series``; writes metrics.json and table_ii.txt into ``folder`` and returns the table."""
    from tclflex.forecast.evaluation import (
        hot_water_blend,
        memoised,
        seq2seq_predictor,
        total_load_blend,
    )
    from tclflex.forecast.weights import shipped_weights_dir

    weights = seq2seq_mape if seq2seq_mape is not None else shipped_weights_dir("seq2seq-mape")
    trees = BoostedTotalLoad.load(folder)
    base = memoised(hot_water_blend(seq2seq_predictor(weights)))
    tree_forecast = memoised(trees.predict)
    rows = {
        "seq2seq-mape+lin": base,
        "seq2seq-mape+lin+gbm": total_load_blend(base, tree_forecast),
        "gbm (total)": total_load_blend(base, tree_forecast, weight=1.0),
    }
    scores = score(series, rows)
    table = (
        format_table(scores) + "\n(gbm (total): the trees' total load alone; its other targets are seq2seq-mape+lin's)"
    )
    about = {k: v for k, v in trees.about.items() if k != "validation_history"}  # that is in boosted.json
    metrics = {"model": about, "seq2seq_mape": str(weights), "scores": scores}
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (folder / "table_ii.txt").write_text(table + "\n")
    return table
