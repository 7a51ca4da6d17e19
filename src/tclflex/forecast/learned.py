"""The seq2seq forecasters in the closed loop (the forecaster ``seq2seq``), with the shipped weights.

Forecasts do not depend on the control (they predict the no-storage loads), so all of a district's forecasts
are computed at once, in large batches, on the zone's full data (a test-split hour keeps its real look-back,
across the odd months it follows), and cached on disk (``tclflex.core.cache``: the user cache folder, bounded,
``tclflex cache info|clear``) keyed by the weights and the data. At hour t: lead 0 is the actual hour t (the
convention of the simple forecasters); leads 1..12 come from the models; the net demand past lead 12 is NaN, so
the aggregator's filter truncates there; the outdoor temperature is the data's own forecast (the latest 6/12 h
prediction columns published by hour t, ``features.weather_forecast``), not the actual weather.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path
from typing import Any

import numpy as np

from tclflex.core.cache import load_array, store_array
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.data import DistrictData, schema
from tclflex.forecast.base import no_storage_net_kwh, window
from tclflex.forecast.features import (
    ODD_MONTHS,
    BuildingStats,
    ZoneSeries,
    building_stats,
    nearest_climate_zone,
    zone_series,
)
from tclflex.forecast.schedule import schedule_forecast
from tclflex.forecast.weather import weather_forecast
from tclflex.forecast.weights import shipped_weights_dir

log = logging.getLogger(__name__)

CACHE_KIND = "forecasts"


def _fingerprint(weights_dir: Path, data: DistrictData, stats: BuildingStats, boosted_dir: Path | None = None) -> str:
    from tclflex.forecast.boosted import MODEL_FILE
    from tclflex.forecast.train import INFERENCE_THREADS
    from tclflex.forecast.weights import weight_files

    digest = hashlib.sha256(f"inference threads {INFERENCE_THREADS}".encode())  # forecasts made on that many
    for path in weight_files(weights_dir):
        if not path.is_file():
            raise ConfigError(f"{path}: no forecaster weights; run `tclflex forecast train` to make them")
        digest.update(path.read_bytes())
    if boosted_dir is not None:
        digest.update(b"boosted" + (boosted_dir / MODEL_FILE).read_bytes())
    for arr in (data.weather, data.series, data.month, data.hour, stats.static, stats.state_mean, stats.state_std):
        digest.update(np.ascontiguousarray(arr).tobytes())
    digest.update(repr([(b.name, b.pv_installed_kw) for b in data.buildings]).encode())
    return digest.hexdigest()[:24]


def training_months(weights_dir: Path) -> tuple[int, ...]:
    """The training months of a weights folder (the odd ones for weights that record none, as the shipped ones)."""
    from tclflex.forecast.train import trained_on

    return _months_of(trained_on(weights_dir))


def _months_of(districts: list[dict[str, Any]]) -> tuple[int, ...]:
    return tuple(int(m) for m in districts[0].get("train_months", ODD_MONTHS)) if districts else ODD_MONTHS


def check_trained_on(weights_dir: Path, data: DistrictData) -> tuple[int, ...]:
    """The training months of a weights folder (``training_months``); a warning when the folder records the
    districts it was trained on and ``data`` is none of them."""
    from tclflex.data import data_fingerprint
    from tclflex.forecast.train import trained_on

    districts = trained_on(weights_dir)
    if districts and data_fingerprint(data) not in {d.get("fingerprint") for d in districts}:
        names = ", ".join(str(d.get("name")) for d in districts)
        log.warning(f"{weights_dir}: trained on {names}, not on district {data.name}; its forecasts there may be "
                    f"poor (tclflex forecast train --data DIR trains on a district)")  # fmt: skip
    return _months_of(districts)


def zone_index(data: DistrictData, weights_dir: Path | None = None) -> int:
    """The 0-based index of the one-hot climate-zone feature: for a district a weights folder records it was
    trained on, the index it was trained with; for any other, the zone of the nearest climate
    (``features.nearest_climate_zone``) among the bundled zones the weights were trained on (all four for the
    shipped ones, and for weights trained on folders only): a bundled zone's own, unless the weights never saw it."""
    from tclflex.data import ZONES, data_fingerprint
    from tclflex.forecast.train import trained_on

    districts = trained_on(weights_dir) if weights_dir is not None else []
    if districts:
        fingerprint = data_fingerprint(data)
        for d in districts:
            if d.get("fingerprint") == fingerprint and isinstance(d.get("zone_index"), int):
                return int(d["zone_index"])
    trained = tuple(int(d["zone_index"]) + 1 for d in districts if d.get("bundled") and "zone_index" in d)
    return nearest_climate_zone(data, trained or ZONES) - 1


def district_series(data: DistrictData, weights_dir: Path | None = None) -> ZoneSeries:
    """A district's series as a weights folder's models read it (the shipped ones by default): the climate-zone
    index and the training months the weights record (``zone_index``, ``check_trained_on``)."""
    wdir = weights_dir or shipped_weights_dir()
    return zone_series(data, zone_index(data, wdir), train_months=check_trained_on(wdir, data))


def predict_all_hours(
    full_data: DistrictData,
    weights_dir: Path | None = None,
    stats: BuildingStats | None = None,
    boosted_dir: Path | None = None,
) -> FloatArray:
    """(H, B, 12, 4) the models' forecasts made at every hour of the full data (leads 1..12); ``stats`` default
    to the full data's training months; given ``boosted_dir``, the total load is averaged with the boosted
    trees' there (``evaluation.total_load_blend``)."""
    from tclflex.forecast.boosted import BoostedTotalLoad
    from tclflex.forecast.evaluation import seq2seq_predictor, total_load_blend

    wdir = weights_dir or shipped_weights_dir()
    months = check_trained_on(wdir, full_data)
    index = zone_index(full_data, wdir)
    stats = stats if stats is not None else building_stats(full_data, index, months)
    trees = BoostedTotalLoad.load(boosted_dir) if boosted_dir is not None else None  # checked before the cache
    key = _fingerprint(wdir, full_data, stats, boosted_dir)
    shape = (full_data.n_hours, full_data.n_buildings, 12, 4)
    cached = load_array(CACHE_KIND, key, shape)
    if cached is not None:
        return cached
    series = zone_series(full_data, index, stats, months)
    predictor = seq2seq_predictor(wdir)
    if trees is not None:
        predictor = total_load_blend(predictor, trees.predict)
    h, b = full_data.n_hours, full_data.n_buildings
    t = np.repeat(np.arange(h), b)
    bb = np.tile(np.arange(b), h)
    out = predictor(series, t, bb).reshape(h, b, 12, 4)
    store_array(CACHE_KIND, key, out)
    return out


COOLING_CACHE_KIND = "cooling-trees"


def cooling_trees_all_hours(
    full_data: DistrictData, full_pred: FloatArray, months: tuple[int, ...]
) -> FloatArray | None:
    """(H, B, 12) ``forecast.cooling``'s corrected cooling forecasts at every hour of the full data, from the
    model's (``full_pred``: ``predict_all_hours``), fitted on ``months``; cached, keyed by the data, the model's
    forecasts and the months. None where the data has too few training hours (``corrected_cooling_kwh``)."""
    import lightgbm

    from tclflex.forecast import cooling

    about = f"cooling trees {cooling.FORMAT} {cooling.FEATURES} {cooling.ROUNDS} {cooling.PARAMS} {months}"
    digest = hashlib.sha256(f"{about} lightgbm {lightgbm.__version__}".encode())
    for arr in (full_pred, full_data.weather, full_data.series, full_data.month, full_data.hour, full_data.day_type):
        digest.update(np.ascontiguousarray(arr).tobytes())
    key = digest.hexdigest()[:24]
    shape = (full_data.n_hours, full_data.n_buildings, cooling.LEADS)
    cached = load_array(COOLING_CACHE_KIND, key, shape)
    if cached is not None:
        return cached
    out = cooling.corrected_cooling_kwh(full_data, np.maximum(full_pred[..., 1], 0.0), months)
    if out is not None:
        store_array(COOLING_CACHE_KIND, key, out)
    return out


class Seq2SeqForecaster:
    """The learned forecasts for a district that is the full data or hours taken from it (the test split); with
    ``boosted_dir``, the total load averaged with the boosted trees' (``+gbm``); with ``schedule``, the model's
    schedule forecast (``forecast.schedule``: its cooling and PV, the non-shiftable and hot-water loads of the
    same hour one and two weeks before), its cooling corrected by ``forecast.cooling``'s trees with
    ``cooling_trees`` (fitted on the weights' training months of the full data, cached beside the forecasts)."""

    def __init__(
        self,
        data: DistrictData,
        full_data: DistrictData,
        weights_dir: Path | None = None,
        stats: BuildingStats | None = None,
        boosted_dir: Path | None = None,
        *,
        schedule: bool = False,
        cooling_trees: bool = False,
    ) -> None:
        src = data.hours_in_source
        if full_data.n_hours <= int(src.max()):
            raise ConfigError("the seq2seq forecaster needs the full data the district was taken from")
        if data.source_hour is not None and full_data.source_hour is None and full_data.n_hours == data.n_hours:
            raise ConfigError("the seq2seq forecaster needs the full data the district was taken from")
        full_pred = predict_all_hours(full_data, weights_dir, stats, boosted_dir)  # (H_full, B, 12, 4)
        pred = full_pred[src]
        pv_kw = np.array([x.pv_installed_kw for x in data.buildings])
        actual_net = no_storage_net_kwh(data)  # (H, B)
        net_pred = pred[..., 0] - pv_kw[None, :, None] * pred[..., 3] / 1000.0  # (H, B, 12), Eq. (3)
        self._net = np.concatenate([actual_net[:, :, None], net_pred], axis=2)  # leads 0..12
        loads = np.stack([data.building_series(schema.COOLING_LOAD), data.building_series(schema.DHW_LOAD)], -1)
        self._loads = np.concatenate([loads[:, :, None, :], np.maximum(pred[..., 1:3], 0.0)], axis=2)  # (H,B,13,2)
        t_full = weather_forecast(full_data, src, 12)[..., 0]  # (H, 12) leads 1..12 from rows <= t
        t_now = data.weather_series(schema.OUTDOOR_TEMPERATURE)
        self._t_out = np.concatenate([t_now[:, None], t_full], axis=1)  # (H, 13)
        if schedule and cooling_trees:
            months = training_months(weights_dir or shipped_weights_dir())
            trees = cooling_trees_all_hours(full_data, full_pred, months)
            if trees is not None:
                self._loads[:, :, 1:, 0] = trees[src]
        if schedule:
            solar = pred[..., 3]  # (H, B, 12) W per kW installed
            self._net, self._loads = schedule_forecast(data, full_data, self._net, self._loads, solar, self._t_out)

    def _lead_block(self, table: FloatArray, hour: int, horizon: int) -> FloatArray:
        row = window(table, hour, 1)[0]  # (B, 13, ...) clamped at the data's ends
        n = row.shape[1]
        if horizon <= n:
            return np.asarray(row[:, :horizon])
        pad_shape = (row.shape[0], horizon - n, *row.shape[2:])
        return np.concatenate([row, np.full(pad_shape, np.nan)], axis=1)

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        return np.ascontiguousarray(self._lead_block(self._net, hour, horizon))

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        block = self._lead_block(self._loads, hour, horizon)
        return np.ascontiguousarray(np.where(np.isnan(block), 0.0, block))

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        row = window(self._t_out, hour, 1)[0]
        return np.asarray(row[np.minimum(np.arange(horizon), len(row) - 1)])
