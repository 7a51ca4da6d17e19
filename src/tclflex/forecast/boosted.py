"""Beyond the paper: gradient-boosted trees (LightGBM) for the total load, to average with the seq2seq models.

One model for all 36 buildings and the 12 leads: a row is a (zone, building, origin t, lead k); its target is the
total load P_total (Eq. (3)) at t+k divided by the building's mean total load over the training months, and its
features (``FEATURES``) are the calendar of t+k, the lead, the zone and building (categorical), the building's
loads at and before t (the total load at t, t-1, t-2, t-3, t-6, t-12 and at t+k-24, -48, -72, -168, -336, the
mean of the same hour over the last 7 days and the median over the last 4 weeks; the non-shiftable, cooling and
hot-water loads at t and a day and a week before t+k), the weather forecast for t+k published by hour t
(``features.weather_forecast``), the actual weather and the indoor state at t, and the building's static
attributes (training-month statistics). Every lag is at or before t (the same-hour lags are >= 24 h, above the
12-hour horizon), so a forecast made at t reads rows <= t only.

Training: the origins whose 12 target hours lie in the odd months of the four zones (the lags may reach back into
the even months, as the seq2seq models' weekly lags and ``forecast.linear`` do: those are past inputs, never
targets); validation, for early stopping, the origins in the last five days of each odd month, as for the seq2seq
models. The loss is Table II's MAPE: the absolute error weighted by 1 / actual, on the rows whose actual exceeds
``MAPE_FLOOR`` of the building's training-month maximum (LightGBM's L1 objective with those weights: a weighted
median, the forecast the MAPE asks for).

Table II's ``seq2seq-mape+lin+gbm`` row averages this forecast of the total load with ``seq2seq-mape``'s, equal
weights fixed beforehand (``evaluation.total_load_blend``).
"""

from __future__ import annotations

import gzip
import json
import logging
import time
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray, IntArray
from tclflex.forecast.features import ZoneSeries, origins
from tclflex.forecast.weather import weather_forecast

log = logging.getLogger(__name__)


HORIZON_H = 12
BOOSTED_FORMAT = 1
MODEL_FILE = "total_load.txt.gz"
ABOUT_FILE = "boosted.json"
VALIDATION_FROM_DAY = 26  # the last five days of each odd month (as ``train._windows``)

TOTAL, INDOOR_T, INDOOR_RH, UNMET, NON_SHIFTABLE, COOLING, DHW = 0, 1, 2, 3, 4, 6, 7  # ZoneSeries.building columns
LAGS_BEFORE_ORIGIN_H = (0, 1, 2, 3, 6, 12)  # total load at t - l
LAGS_BEFORE_TARGET_H = (24, 48, 72, 168, 336)  # total load at t + k - l; all > HORIZON_H: in the origin's past
N_STATIC = 5  # building type, PV kW, annual hot-water, cooling and total demand (``BuildingStats.static``)
FEATURES: tuple[str, ...] = (
    "hour of t+k", "day type of t+k", "day of year of t+k", "lead k [h]", "zone", "building",
    *(f"total load at t-{lag}" for lag in LAGS_BEFORE_ORIGIN_H),
    *(f"total load at t+k-{lag}" for lag in LAGS_BEFORE_TARGET_H),
    "total load, mean of t+k-24j, j=1..7", "total load, median of t+k-168j, j=1..4",
    "non-shiftable load at t", "non-shiftable load at t+k-24", "non-shiftable load at t+k-168",
    "cooling load at t", "cooling load at t+k-24", "cooling load at t+k-168",
    "hot-water load at t", "hot-water load at t+k-24",
    "forecast temperature at t+k [C]", "forecast humidity at t+k [%]",
    "forecast diffuse solar at t+k [W/m2]", "forecast direct solar at t+k [W/m2]",
    "temperature at t [C]", "humidity at t [%]", "diffuse solar at t [W/m2]", "direct solar at t [W/m2]",
    *(f"static {i}" for i in range(N_STATIC)),
    "indoor temperature at t [C]", "indoor humidity at t [%]", "unmet setpoint at t",
)  # fmt: skip
CATEGORICAL: tuple[int, ...] = (1, 4, 5)  # day type, zone, building
# lines of LightGBM's model text that prediction does not read (the training statistics of each node, and the
# byte sizes of the trees, which the rest would invalidate): dropped on saving, half the size, same forecasts
_NOT_FOR_PREDICTION = ("tree_sizes=", "split_gain=", "internal_value=", "internal_weight=", "internal_count=",
                       "leaf_weight=", "leaf_count=")  # fmt: skip


@dataclass(frozen=True)
class BoostConfig:
    """LightGBM's settings for the total-load model (``tclflex forecast boost``).

    Attributes:
        learning_rate, num_leaves, min_data_in_leaf, feature_fraction, bagging_fraction: LightGBM's.
        max_rounds: at most this many trees; early_stopping_rounds: stop after this many without validation gain.
        max_minutes: wall-clock budget of the training (the best trees so far are kept).
        origin_stride: train on every n-th origin (1: all; tests use a coarse stride).
        zones: the climate zones trained on.
        threads, seed: LightGBM's threads and random seed (bagging, feature fraction).
    """

    learning_rate: float = 0.1
    num_leaves: int = 63
    min_data_in_leaf: int = 200
    feature_fraction: float = 0.8
    bagging_fraction: float = 0.8
    max_rounds: int = 3000
    early_stopping_rounds: int = 100
    max_minutes: float = 25.0
    origin_stride: int = 1
    zones: tuple[int, ...] = (1, 2, 3, 4)
    threads: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        checks = {
            "learning_rate": self.learning_rate > 0, "num_leaves": self.num_leaves >= 2,
            "min_data_in_leaf": self.min_data_in_leaf >= 1, "feature_fraction": 0 < self.feature_fraction <= 1,
            "bagging_fraction": 0 < self.bagging_fraction <= 1, "max_rounds": self.max_rounds >= 1,
            "early_stopping_rounds": self.early_stopping_rounds >= 1, "max_minutes": self.max_minutes > 0,
            "origin_stride": self.origin_stride >= 1, "threads": self.threads >= 1,
            "zones": bool(self.zones) and all(z in (1, 2, 3, 4) for z in self.zones),
        }  # fmt: skip
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(f"BoostConfig: out of range: {', '.join(f'{n}={getattr(self, n)!r}' for n in bad)}")

    def lightgbm_params(self) -> dict[str, Any]:
        return {
            "objective": "l1", "learning_rate": self.learning_rate, "num_leaves": self.num_leaves,
            "min_data_in_leaf": self.min_data_in_leaf, "feature_fraction": self.feature_fraction,
            "bagging_fraction": self.bagging_fraction, "bagging_freq": 1, "num_threads": self.threads,
            "seed": self.seed, "deterministic": True, "force_row_wise": True, "verbose": -1,
        }  # fmt: skip


def _lightgbm() -> Any:
    try:
        import lightgbm
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the boosted total-load model needs LightGBM: pip install 'tclflex[forecast]'") from exc
    return lightgbm


def load_scale_kwh(series: ZoneSeries, b: IntArray) -> FloatArray:
    """(N,) each building's mean total load over the training months: the unit of the model's loads."""
    return np.asarray(np.maximum(series.stats.state_mean[b, TOTAL], 1e-3))


def design(series: ZoneSeries, t: IntArray, b: IntArray, lead: int) -> NDArray[np.float32]:
    """(N, len(FEATURES)) the features of the total load at t+lead of buildings b, from rows <= t of ``series``
    (lags before the data's first hour read its first hour; the calendar of target hours past its last hour is
    the last hour's)."""
    data, state = series.data, series.building
    target = t + lead
    in_data = np.minimum(target, data.n_hours - 1)  # the calendar of hours past the data's end: its last hour's
    scale = load_scale_kwh(series, b)

    def at(column: int, hours: IntArray) -> FloatArray:
        return np.asarray(state[np.maximum(hours, 0), b, column] / scale)

    n = len(t)
    columns: list[Any] = [
        (data.hour[in_data] - 1) % 24, data.day_type[in_data], (target // 24) % 365, np.full(n, lead),
        np.full(n, series.zone), b,
        *(at(TOTAL, t - lag) for lag in LAGS_BEFORE_ORIGIN_H),
        *(at(TOTAL, target - lag) for lag in LAGS_BEFORE_TARGET_H),
        np.mean([at(TOTAL, target - 24 * j) for j in range(1, 8)], axis=0),
        np.median([at(TOTAL, target - 168 * j) for j in range(1, 5)], axis=0),
        at(NON_SHIFTABLE, t), at(NON_SHIFTABLE, target - 24), at(NON_SHIFTABLE, target - 168),
        at(COOLING, t), at(COOLING, target - 24), at(COOLING, target - 168),
        at(DHW, t), at(DHW, target - 24),
        *weather_forecast(data, t, lead)[:, lead - 1, :].T,
        *series.weather[t].T,
        *series.static[b, :N_STATIC].T,
        state[t, b, INDOOR_T], state[t, b, INDOOR_RH], state[t, b, UNMET],
    ]  # fmt: skip
    return np.column_stack(columns).astype(np.float32)


def _training_rows(series: list[ZoneSeries], config: BoostConfig) -> dict[str, Any]:
    """Features, targets, weights and the validation mask of every scored (origin, building, lead) row."""
    from tclflex.forecast.targets import MAPE_FLOOR, day_of_month

    parts: dict[str, list[Any]] = {"x": [], "y": [], "w": [], "val": []}
    for s in series:
        t = origins(s, 1, HORIZON_H, "train")[:: config.origin_stride]
        validation = day_of_month(s.data)[t] >= VALIDATION_FROM_DAY
        n_b = s.data.n_buildings
        tt, bb = np.repeat(t, n_b), np.tile(np.arange(n_b), len(t))
        scale = load_scale_kwh(s, bb)
        peak = s.targets[s.train_mask, :, TOTAL].max(axis=0)[bb] / scale
        for lead in range(1, HORIZON_H + 1):
            y = s.targets[tt + lead, bb, TOTAL] / scale
            scored = y > MAPE_FLOOR * peak
            parts["x"].append(design(s, tt[scored], bb[scored], lead))
            parts["y"].append(y[scored])
            parts["w"].append(1.0 / y[scored])
            parts["val"].append(np.repeat(validation, n_b)[scored])
        log.info(f"zone {s.zone + 1}: {sum(len(y) for y in parts['y'])} rows so far")
    return {k: np.concatenate(v) for k, v in parts.items()}


class BoostedTotalLoad:
    """The trained LightGBM model of the total load (forecasts in kWh); ``about`` holds its configuration and
    training record."""

    def __init__(self, booster: Any, about: dict[str, Any]) -> None:
        self.booster = booster
        self.about = about

    def predict(self, series: ZoneSeries, t: IntArray, b: IntArray, threads: int = 2) -> FloatArray:
        """(N, 12) total-load forecasts [kWh] made at origins t for buildings b, from the rows <= t of ``series``."""
        out = np.empty((len(t), HORIZON_H))
        scale = load_scale_kwh(series, b)
        for lead in range(1, HORIZON_H + 1):
            x = design(series, t, b, lead)
            out[:, lead - 1] = self.booster.predict(x, num_threads=threads) * scale
        return np.maximum(out, 0.0)

    def save(self, folder: Path) -> None:
        """Write the trees (gzip-compressed text) and ``boosted.json`` (format, configuration, training record)."""
        folder.mkdir(parents=True, exist_ok=True)
        text = self.booster.model_to_string(num_iteration=self.about["best_iteration"])
        text = "\n".join(line for line in text.split("\n") if not line.startswith(_NOT_FOR_PREDICTION))
        (folder / MODEL_FILE).write_bytes(gzip.compress(text.encode(), compresslevel=9, mtime=0))
        (folder / ABOUT_FILE).write_text(json.dumps(self.about, indent=2))

    @staticmethod
    def load(folder: Path) -> BoostedTotalLoad:
        """The model saved in ``folder``; an error naming ``tclflex forecast boost`` if it is missing or of
        another format."""
        lgb = _lightgbm()

        model, about_file = folder / MODEL_FILE, folder / ABOUT_FILE
        if not model.is_file() or not about_file.is_file():
            raise ConfigError(f"{folder}: no boosted total-load model; run `tclflex forecast boost` to make it")
        try:
            about = json.loads(about_file.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ConfigError(f"{about_file}: not readable JSON ({type(exc).__name__}); run `tclflex forecast boost` "
                              "again") from None  # fmt: skip
        if (
            not isinstance(about, dict)
            or about.get("format") != BOOSTED_FORMAT
            or about.get("features") != list(FEATURES)
        ):
            raise ConfigError(
                f"{about_file}: format {about.get('format')!r} or features differ from this version's "
                f"({BOOSTED_FORMAT}); run `tclflex forecast boost` again"
            )
        try:
            booster = lgb.Booster(model_str=gzip.decompress(model.read_bytes()).decode())
        except Exception as exc:  # a damaged gzip, text that is not a LightGBM model
            raise ConfigError(f"{model}: not a readable boosted model ({type(exc).__name__}); run `tclflex forecast "
                              "boost` again") from None  # fmt: skip
        return BoostedTotalLoad(booster, about)


def shipped_boosted_dir() -> Path:
    """The folder of the boosted total-load model shipped inside the package."""
    return Path(str(resources.files("tclflex.forecast").joinpath("weights"))) / "boosted"


def train_boosted(series: list[ZoneSeries], config: BoostConfig) -> BoostedTotalLoad:
    """Fit the total-load trees on the odd months of ``series`` (progress every 100 trees, logged),
    early-stopped on the validation days' MAPE, within ``config.max_minutes``."""
    lgb = _lightgbm()

    start = time.perf_counter()
    rows = _training_rows(series, config)
    val = rows["val"]
    if not val.any() or val.all():
        raise ConfigError("boosted training needs both training and validation origins; use more data")
    log.info(f"{len(val) - int(val.sum())} training rows, {int(val.sum())} validation rows, {len(FEATURES)} features")
    categorical = list(CATEGORICAL)
    train_set = lgb.Dataset(rows["x"][~val], rows["y"][~val], weight=rows["w"][~val],
                            categorical_feature=categorical, free_raw_data=True)  # fmt: skip
    val_set = lgb.Dataset(rows["x"][val], rows["y"][val], weight=rows["w"][val],
                          categorical_feature=categorical, reference=train_set)  # fmt: skip
    mean_weight = float(np.mean(rows["w"][val]))  # the weighted L1 times the mean weight is the MAPE
    del rows
    history: list[tuple[int, float]] = []
    budget_s = 60.0 * config.max_minutes
    stopped_by = ["max_rounds"]

    def progress(env: Any) -> None:
        mape = float(env.evaluation_result_list[0][2]) * mean_weight
        history.append((env.iteration + 1, mape))
        if (env.iteration + 1) % 100 == 0:
            log.info(f"tree {env.iteration + 1}: validation MAPE {mape:.4f} ({time.perf_counter() - start:.0f} s)")
        if time.perf_counter() - start > budget_s:
            stopped_by[0] = "max_minutes"
            best = min(history, key=lambda h: h[1])
            raise lgb.callback.EarlyStopException(best[0] - 1, env.evaluation_result_list)

    booster = lgb.train(
        config.lightgbm_params(),
        train_set,
        num_boost_round=config.max_rounds,
        valid_sets=[val_set],
        callbacks=[progress, lgb.early_stopping(config.early_stopping_rounds, verbose=False)],
    )
    best_iteration = int(booster.best_iteration) if booster.best_iteration > 0 else booster.current_iteration()
    if stopped_by[0] == "max_rounds" and booster.current_iteration() < config.max_rounds:
        stopped_by[0] = "early_stopping"
    validation_mape = dict(history)[best_iteration]
    seconds = time.perf_counter() - start
    log.info(f"best tree count {best_iteration}, validation MAPE {validation_mape:.4f} ({seconds:.0f} s, "
           f"stopped by {stopped_by[0]})")  # fmt: skip
    about = {
        "format": BOOSTED_FORMAT,
        "features": list(FEATURES),
        "config": asdict(config),
        "lightgbm": lgb.__version__,
        "best_iteration": best_iteration,
        "validation_mape": validation_mape,
        "validation_history": history,
        "stopped_by": stopped_by[0],
        "seconds": seconds,
    }
    return BoostedTotalLoad(booster, about)
