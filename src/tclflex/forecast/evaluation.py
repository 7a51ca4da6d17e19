"""Table II: the forecasters scored on the even months, beside persistence and same-hour-yesterday.

See :mod:`tclflex.forecast.train` for the definitions of RMSE and MAPE and the averaging.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.forecast.features import ZoneSeries, load_batch, origins, solar_batch
from tclflex.forecast.targets import MAPE_FLOOR, TARGET_NAMES
from tclflex.forecast.train import load_weights, normalise_load, normalise_solar, predict
from tclflex.forecast.weights import weight_sets

Predictor = Callable[[ZoneSeries, NDArray[np.int64], NDArray[np.int64]], FloatArray]
"""(series, origins, building) -> (N, H, 4): total load, cooling, hot water, solar per kW."""
LoadPredictor = Callable[[ZoneSeries, NDArray[np.int64], NDArray[np.int64]], FloatArray]
"""(series, origins, building) -> (N, H): one target's forecast (the boosted total load)."""


def _actual(series: ZoneSeries, hours: NDArray[np.int64], b: NDArray[np.int64]) -> FloatArray:
    h = np.minimum(hours, len(series.month) - 1)
    return np.concatenate([series.targets[h, b[:, None]], series.solar[h][..., None]], axis=-1)


def baseline(kind: str) -> Predictor:
    """persistence or yesterday, on every target."""

    def run(series: ZoneSeries, t: NDArray[np.int64], b: NDArray[np.int64]) -> FloatArray:
        horizon = 12
        lead = np.arange(1, horizon + 1)
        src = np.repeat(t[:, None], horizon, axis=1) if kind == "persistence" else t[:, None] + lead[None, :] - 24
        return _actual(series, np.maximum(src, 0), b)

    return run


def seq2seq_predictor(weights_dir: Path) -> Predictor:
    """The learned models of a weights folder; an ensemble's forecast is the mean of its members'."""
    members = [_one_set(folder) for folder in weight_sets(weights_dir)]
    if len(members) == 1:
        return members[0]

    def run(series: ZoneSeries, t: NDArray[np.int64], b: NDArray[np.int64]) -> FloatArray:
        return np.asarray(np.mean([member(series, t, b) for member in members], axis=0))

    return run


def _one_set(weights_dir: Path) -> Predictor:
    load_model, load_cfg, load_norm, _ = load_weights(weights_dir / "load.pt")
    solar_model, solar_cfg, solar_norm, _ = load_weights(weights_dir / "solar.pt")

    def run(series: ZoneSeries, t: NDArray[np.int64], b: NDArray[np.int64]) -> FloatArray:
        lb, hz = load_cfg.lookback_h, load_cfg.horizon_h
        loads = predict(load_model, normalise_load(load_batch(series, t, b, lb, hz), series, b, load_norm))
        ut, inverse = np.unique(t, return_inverse=True)
        solar = predict(solar_model, normalise_solar(solar_batch(series, ut, solar_cfg.lookback_h, hz), solar_norm))
        return np.concatenate([loads, solar[inverse]], axis=-1)

    return run


HOT_WATER = TARGET_NAMES.index("dhw_load_kwh")


def hot_water_blend(base: Predictor, weight: float = 0.5) -> Predictor:
    """``base`` with its hot-water forecast averaged with the per-building linear models fitted for the MAPE
    (``forecast.linear``): (1 - weight) * base + weight * linear; the other targets are ``base``'s."""
    from tclflex.forecast.linear import LinearLeadModels

    fitted: list[tuple[ZoneSeries, LinearLeadModels]] = []  # per series (a zone), fitted on its training months once

    def run(series: ZoneSeries, t: NDArray[np.int64], b: NDArray[np.int64]) -> FloatArray:
        models = next((m for s, m in fitted if s is series), None)
        if models is None:
            models = LinearLeadModels(series, HOT_WATER)
            fitted.append((series, models))
        out = base(series, t, b).copy()
        out[..., HOT_WATER] = (1 - weight) * out[..., HOT_WATER] + weight * models.predict(t, b)
        return out

    return run


TOTAL_LOAD = TARGET_NAMES.index("total_load_kwh")


def total_load_blend(base: Predictor, trees: LoadPredictor, weight: float = 0.5) -> Predictor:
    """``base`` with its total-load forecast averaged with ``trees``' (the boosted model's
    ``BoostedTotalLoad.predict``, ``forecast.boosted``): (1 - weight) * base + weight * trees; the other targets
    are ``base``'s."""

    def run(series: ZoneSeries, t: NDArray[np.int64], b: NDArray[np.int64]) -> FloatArray:
        out = base(series, t, b).copy()
        out[..., TOTAL_LOAD] = (1 - weight) * out[..., TOTAL_LOAD] + weight * trees(series, t, b)
        return out

    return run


def memoised(predictor: Predictor) -> Predictor:
    """``predictor`` (or a ``LoadPredictor``) remembering its last call: several Table II rows built on one model
    score it once."""
    last: list[Any] = []

    def run(series: ZoneSeries, t: NDArray[np.int64], b: NDArray[np.int64]) -> FloatArray:
        if last and last[0] is series and np.array_equal(last[1], t) and np.array_equal(last[2], b):
            return np.asarray(last[3])
        out = predictor(series, t, b)
        last[:] = [series, t.copy(), b.copy(), out]
        return out

    return run


def table_ii_predictors(models: dict[str, Path], boosted: Path | None = None) -> dict[str, Predictor]:
    """Table II's rows: the learned models (name -> weights folder; ``seq2seq-mape`` also with its hot water
    averaged with the linear models, ``seq2seq-mape+lin``, and, given the folder of a boosted total-load model,
    with its total load averaged with the trees' too, ``seq2seq-mape+lin+gbm``), then persistence and
    same-hour-yesterday."""
    learned = {name: memoised(seq2seq_predictor(path)) for name, path in models.items()}  # each scored once
    if "seq2seq-mape" in learned:
        learned["seq2seq-mape+lin"] = memoised(hot_water_blend(learned["seq2seq-mape"]))
        if boosted is not None:
            from tclflex.forecast.boosted import BoostedTotalLoad

            trees = BoostedTotalLoad.load(boosted)
            learned["seq2seq-mape+lin+gbm"] = total_load_blend(learned["seq2seq-mape+lin"], trees.predict)
    return {**learned, "persistence": baseline("persistence"), "yesterday": baseline("yesterday")}


def shipped_models() -> dict[str, Path]:
    """The shipped learned models that are in the package, by name."""
    from tclflex.forecast.weights import SEQ2SEQ_MODELS, shipped_weights_dir

    folders = {name: shipped_weights_dir(name) for name in SEQ2SEQ_MODELS}
    return {name: f for name, f in folders.items() if name == "seq2seq" or _holds_weights(f)}


def models_in(weights_dir: Path) -> dict[str, Path]:
    """A weights folder of ``tclflex forecast train`` as Table II's models: its one model, named by its loss."""
    from tclflex.forecast.targets import model_name

    _, model_config, _, _ = load_weights(weight_sets(weights_dir)[0] / "load.pt")
    return {model_name(model_config.loss): weights_dir}


def _holds_weights(folder: Path) -> bool:
    try:
        return bool(weight_sets(folder))
    except ConfigError:
        return False


def score(series_list: list[ZoneSeries], predictors: dict[str, Predictor], stride_h: int = 1) -> dict[str, Any]:
    """Per method and target: rmse and mape, each {mean, std, n} over buildings (solar: zones); forecasts made at
    every ``stride_h``-th origin of the held-out hours (1: every one, as Table II)."""
    per: dict[str, dict[str, dict[str, list[float]]]] = {
        m: {name: {"rmse": [], "mape": []} for name in TARGET_NAMES} for m in predictors
    }
    for s in series_list:
        t = origins(s, 24, 12, "test")[::stride_h]
        n_b = s.data.n_buildings
        tt = np.repeat(t, n_b)
        bb = np.tile(np.arange(n_b), len(t))
        actual = _actual(s, tt[:, None] + np.arange(1, 13)[None, :], bb)
        even = ~s.train_mask  # the held-out hours
        for method, fn in predictors.items():
            pred = fn(s, tt, bb)
            for k, name in enumerate(TARGET_NAMES):
                buildings = range(1) if name == "solar_w_per_kw" else range(n_b)
                for b in buildings:
                    if name == "dhw_load_kwh" and not s.has_dhw[b]:
                        continue
                    rows = bb == b
                    a, p = actual[rows, :, k], pred[rows, :, k]
                    series_max = (s.solar[even] if name == "solar_w_per_kw" else s.targets[even, b, k]).max()
                    mask = a > MAPE_FLOOR * series_max
                    per[method][name]["rmse"].append(float(np.sqrt(np.mean((p - a) ** 2))))
                    per[method][name]["mape"].append(float(np.mean(np.abs(p[mask] - a[mask]) / a[mask])))
    return {
        m: {
            name: {
                metric: {"mean": float(np.mean(v)), "std": float(np.std(v)), "n": len(v)}
                for metric, v in values.items()
            }
            for name, values in targets.items()
        }
        for m, targets in per.items()
    }


PAPER_TABLE_II = {
    "total_load_kwh": {"rmse": "4.36 +- 1.19", "mape": "7.1 +- 2.9 %"},
    "dhw_load_kwh": {"rmse": "0.07 +- 0.04", "mape": "12.2 +- 5.7 %"},
    "cooling_load_kwh": {"rmse": "0.04 +- 0.01", "mape": "4.2 +- 1.0 %"},
    "solar_w_per_kw": {"rmse": "47.48 +- 1.67", "mape": "3.8 +- 0.2 %"},
}


def format_table(scores: dict[str, Any]) -> str:
    names = {"total_load_kwh": "total load [kWh]", "dhw_load_kwh": "hot water [kWh]",
             "cooling_load_kwh": "cooling [kWh]", "solar_w_per_kw": "solar [W/kW]"}  # fmt: skip
    lines = [f"{'target':<18} {'method':<20} {'RMSE':>18} {'MAPE':>18}", "-" * 77]
    for name in ("total_load_kwh", "dhw_load_kwh", "cooling_load_kwh", "solar_w_per_kw"):
        for method, targets in scores.items():
            r, m = targets[name]["rmse"], targets[name]["mape"]
            lines.append(
                f"{names[name]:<18} {method:<20} {r['mean']:>9.2f} +- {r['std']:<5.2f}"
                f" {100 * m['mean']:>8.1f} +- {100 * m['std']:<4.1f}%"
            )
        paper = PAPER_TABLE_II[name]
        lines.append(f"{names[name]:<18} {'paper':<20} {paper['rmse']:>18} {paper['mape']:>18}")
    lines.append(
        "(held-out months - the even ones by default -, 12 h horizon, mean +- std over buildings; solar over "
        "the districts;"
    )
    lines.append(" MAPE over hours")
    lines.append(" whose actual exceeds 5 % of the series' maximum)")
    return "\n".join(lines)
