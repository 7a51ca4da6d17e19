"""Training and evaluation of the seq2seq forecasters (Table II), and the baselines beside them.

Training: the odd months of all four zones (origins whose look-back and horizon lie in odd months); the
validation set is the origins in the last five days of each odd month. The loss is the paper's MSE of the
standardised targets or, beyond the paper, Table II's MAPE itself (``ModelConfig.loss``); a training can start
from saved weights (``TrainConfig.init_from``), which is how the shipped ``seq2seq-mape`` models were made from
the MSE ones. Evaluation: origins whose 12 target hours
lie in the even months. Scores per target, averaged over the 12 leads:

* RMSE in physical units (kWh; W per kW for solar);
* MAPE = mean of |error| / actual over the target hours whose actual value exceeds 5 % of that series'
  maximum over the even months (the definition behind the reference baseline figures, which it reproduces: same-hour-
  yesterday 26 % total load, 37 % cooling, 59 % hot water, 55 % solar);
* mean +- std over the buildings of the four zones (hot water: the buildings that have a hot-water load; solar:
  over the four zones, one profile each).

Baselines: persistence (every lead = the value at the origin) and same-hour-yesterday (lead k = hour t+k-24).
"""

from __future__ import annotations

import logging
import math
import pickle
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tclflex.core.errors import ConfigError
from tclflex.core.progress import progress_bar
from tclflex.core.types import FloatArray
from tclflex.forecast.features import (
    Batch,
    ZoneSeries,
    load_batch,
    origins,
    solar_batch,
)
from tclflex.forecast.targets import MAPE_FLOOR, day_of_month, model_name
from tclflex.forecast.weights import MEMBER_PREFIX, weight_sets

log = logging.getLogger(__name__)

# 3: the weather features read the latest published prediction of each lead (features.weather_forecast); weights
# trained on format 2's interpolated features are refused rather than fed features they never saw
WEIGHTS_FORMAT = 3

#: The solar model's overrides of ``seq2seq.ModelConfig``: the paper's 32 hidden units and recurrent dropout 0.5,
#: and (beyond the paper) early stopping after 10 epochs without a validation gain rather than 2. A zone's solar
#: validation set is small (744 windows on one zone's odd months) and noisy epoch to epoch: with 2, fine-tuning on
#: a zone it had not seen stopped after 4 epochs, 8-14 % above the home-zone MAPE; with 10, within 4.4 % (one
#: epoch of it takes about a second on one zone).
SOLAR_MODEL: dict[str, Any] = {"hidden": 32, "recurrent_dropout": 0.5, "patience": 10}


@dataclass(frozen=True)
class TrainConfig:
    """What to train (the model hyper-parameters are ``seq2seq.ModelConfig``'s).

    Attributes:
        zones: the bundled zones whose training months train the models (when ``data`` is empty).
        data: a district folder (the ``--data DIR`` layout) to train on instead of the bundled zones.
        train_months: the months (1..12) that train; the others are held out (the paper's: the odd months).
        seed: seeds torch and the batch order.
        max_minutes: a wall-clock budget for the whole training (both models): the solar model gets at most a
            quarter of it, the load model the rest; no epoch starts that the last one's duration says would end
            past it (the first epoch of each model always runs).
        max_train_windows: use at most this many training windows (a random subset; 0 = all), for quick runs.
        max_val_windows: validate on at most this many windows (a random subset; 0 = all), for quick runs.
        threads: torch threads.
        init_from: a folder of weights (load.pt, solar.pt) to start from instead of a random initialisation
            (fine-tuning, e.g. with another loss); empty = random. Their architecture and normaliser must match.
        load, solar: ``seq2seq.ModelConfig`` overrides per model.
    """

    zones: tuple[int, ...] = (1, 2, 3, 4)
    data: str = ""
    train_months: tuple[int, ...] = (1, 3, 5, 7, 9, 11)
    seed: int = 0
    max_minutes: float = 50.0
    max_train_windows: int = 0
    max_val_windows: int = 0
    threads: int = 2
    init_from: str = ""
    load: dict[str, Any] = field(default_factory=dict)
    solar: dict[str, Any] = field(default_factory=lambda: dict(SOLAR_MODEL))


@dataclass
class Normaliser:
    """Standardisation of inputs (global) and of the load targets (per building, from its training months)."""

    weather_mean: list[float]
    weather_std: list[float]
    static_mean: list[float]
    static_std: list[float]

    @staticmethod
    def fit(series: list[ZoneSeries]) -> Normaliser:
        rows = np.concatenate([np.column_stack([s.weather, s.time])[s.train_mask] for s in series])
        static = np.concatenate([s.static for s in series])
        return Normaliser(
            weather_mean=rows.mean(axis=0).tolist(),
            weather_std=np.maximum(rows.std(axis=0), 1e-6).tolist(),
            static_mean=static.mean(axis=0).tolist(),
            static_std=np.maximum(static.std(axis=0), 1e-6).tolist(),
        )


def building_scales(series: ZoneSeries) -> tuple[FloatArray, FloatArray]:
    """(B, 8) mean and std of each building-state column over the training months (loads scaled per building)."""
    return series.stats.state_mean, series.stats.state_std


def normalise_load(batch: Batch, series: ZoneSeries, b: NDArray[np.int64], norm: Normaliser) -> dict[str, FloatArray]:
    """Model-ready float32 arrays for the load model; targets per building standardised (cols 0, 6, 7)."""
    mean_b, std_b = building_scales(series)
    wm, ws = np.array(norm.weather_mean), np.array(norm.weather_std)
    sm, ss = np.array(norm.static_mean), np.array(norm.static_std)
    n_state = mean_b.shape[1]
    n_static = sm.size
    bld = batch.building.copy()
    bld[..., :n_state] = (bld[..., :n_state] - mean_b[b][:, None, :]) / std_b[b][:, None, :]
    bld[..., n_state : n_state + n_static] = (bld[..., n_state : n_state + n_static] - sm) / ss
    target_cols = [0, 6, 7]
    tm, ts = mean_b[b][:, target_cols], std_b[b][:, target_cols]
    lag_mean = np.concatenate([np.broadcast_to(wm[:4], (len(b), 4)), tm, tm], axis=1)[:, None, :]
    lag_std = np.concatenate([np.broadcast_to(ws[:4], (len(b), 4)), ts, ts], axis=1)[:, None, :]
    return {
        "weather_past": ((batch.weather_past - wm) / ws).astype(np.float32),
        "weather_future": ((batch.weather_future - wm) / ws).astype(np.float32),
        "building": bld.astype(np.float32),
        "last": ((batch.last - tm) / ts).astype(np.float32),
        "lags": ((batch.lags - lag_mean) / lag_std).astype(np.float32),
        "targets": ((batch.targets - tm[:, None, :]) / ts[:, None, :]).astype(np.float32),
        "target_mean": tm,
        "target_std": ts,
    }


SOLAR_SCALE = 1000.0  # W per kW


def normalise_solar(batch: Batch, norm: Normaliser) -> dict[str, FloatArray]:
    wm, ws = np.array(norm.weather_mean), np.array(norm.weather_std)
    return {
        "weather_past": ((batch.weather_past - wm) / ws).astype(np.float32),
        "weather_future": ((batch.weather_future - wm) / ws).astype(np.float32),
        "building": np.zeros((batch.last.shape[0], 1, 1), dtype=np.float32),
        "last": (batch.last / SOLAR_SCALE).astype(np.float32),
        "lags": np.concatenate(
            [(batch.lags[..., :4] - wm[:4]) / ws[:4], batch.lags[..., 4:] / SOLAR_SCALE], axis=-1
        ).astype(np.float32),
        "targets": (batch.targets / SOLAR_SCALE).astype(np.float32),
        "target_mean": np.zeros((batch.last.shape[0], 1)),
        "target_std": np.full((batch.last.shape[0], 1), SOLAR_SCALE),
    }


def _windows(series: list[ZoneSeries], kind: str, split: str, lookback: int, horizon: int, norm: Normaliser,
             ) -> dict[str, FloatArray]:  # fmt: skip
    parts = []
    for s in series:
        t = origins(s, lookback, horizon, "train" if split in ("train", "val") else split)
        if split in ("train", "val"):
            day = day_of_month(s.data)[t]
            t = t[(day >= 26) == (split == "val")]
        train_months = s.train_mask
        if kind == "load":
            tt = np.repeat(t, s.data.n_buildings)
            bb = np.tile(np.arange(s.data.n_buildings), len(t))
            part = normalise_load(load_batch(s, tt, bb, lookback, horizon), s, bb, norm)
            series_max = s.targets[train_months].max(axis=0)[bb]  # (N, 3)
        else:
            part = normalise_solar(solar_batch(s, t, lookback, horizon), norm)
            series_max = np.full((len(t), 1), s.solar[train_months].max())
        part["mape_weight"] = mape_weights(part, series_max)
        parts.append(part)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def mape_weights(w: dict[str, FloatArray], series_max: FloatArray) -> FloatArray:
    """(N, H, K) float32 weights that turn the absolute error of the standardised targets into the absolute
    percentage error: |y_hat - y| / y = |z_hat - z| * std / y, on the hours whose actual y exceeds MAPE_FLOOR of
    its series' maximum ``series_max`` (N, K), 0 elsewhere (as Table II scores)."""
    actual = w["targets"] * w["target_std"][:, None, :] + w["target_mean"][:, None, :]
    scored = actual > MAPE_FLOOR * series_max[:, None, :]
    weight = np.where(scored, w["target_std"][:, None, :] / np.where(scored, actual, 1.0), 0.0)
    return weight.astype(np.float32)


def _model_inputs(w: dict[str, FloatArray], idx: NDArray[np.int64]) -> tuple[Any, ...]:
    import torch

    return tuple(torch.from_numpy(np.ascontiguousarray(w[k][idx])) for k in
                 ("weather_past", "weather_future", "building", "last", "lags", "targets"))  # fmt: skip


def _loss(loss: str, pred: Any, target: Any, mape_weight: Any, target_weight: Any = None) -> Any:
    """The batch's loss: the MSE of the standardised targets (weighted per target by ``target_weight``, (K,),
    if given), or the MAPE over the scored hours (``mape_weight`` carries the target weights already)."""
    import torch

    if loss == "mse":
        if target_weight is None:
            target_weight = torch.ones(pred.shape[-1])
        return torch.sum(target_weight * (pred - target) ** 2) / (pred[..., 0].numel() * torch.sum(target_weight))
    return torch.sum(mape_weight * torch.abs(pred - target)) / torch.clamp(torch.count_nonzero(mape_weight), min=1)


def target_weights(model_config: Any, n_targets: int) -> FloatArray:
    """(K,) float32 the loss's weight per target (``ModelConfig.target_weights``; empty = all 1)."""
    weights = model_config.target_weights or (1.0,) * n_targets
    if len(weights) != n_targets:
        raise ConfigError(f"target_weights has {len(weights)} entries, the model {n_targets} targets")
    return np.asarray(weights, dtype=np.float32)


def fit_model(
    kind: str,
    series: list[ZoneSeries],
    norm: Normaliser,
    model_config: Any,
    config: TrainConfig,
    init_state: dict[str, Any] | None = None,
    deadline_s: float | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Train one model (``load`` or ``solar``) with Adam on ``model_config.loss``, early-stopped on the validation
    windows; from ``init_state`` (a state dict) if given; by ``deadline_s`` (a ``time.perf_counter()`` time;
    default ``config.max_minutes`` from now): no epoch starts that the last one's duration says would end past it."""
    deadline = time.perf_counter() + 60 * config.max_minutes if deadline_s is None else deadline_s
    import torch

    from tclflex.forecast.seq2seq import LoadModel, SolarModel

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    lb, hz = model_config.lookback_h, model_config.horizon_h
    train = _windows(series, kind, "train", lb, hz, norm)
    val = _windows(series, kind, "val", lb, hz, norm)
    n_train = len(train["last"])
    if config.max_train_windows and n_train > config.max_train_windows:
        keep = rng.choice(n_train, config.max_train_windows, replace=False)
        train = {k: v[keep] for k, v in train.items()}
        n_train = len(keep)
    n_val = len(val["last"])
    if config.max_val_windows and n_val > config.max_val_windows:
        keep = np.sort(rng.choice(n_val, config.max_val_windows, replace=False))
        val = {k: v[keep] for k, v in val.items()}
    wf = train["weather_past"].shape[-1]
    n_lag = train["lags"].shape[-1]
    model = (
        LoadModel(wf, train["building"].shape[-1], train["last"].shape[-1], model_config, n_lag)
        if kind == "load"
        else SolarModel(wf, model_config, n_lag)
    )
    if init_state is not None:
        model.load_state_dict(init_state)
    loss_name = model_config.loss
    weight_np = target_weights(model_config, train["last"].shape[-1])
    for part in (train, val):  # the MAPE's per-hour weights take the target weights (a no-op when all 1)
        part["mape_weight"] = part["mape_weight"] * weight_np
    target_weight = torch.from_numpy(weight_np)
    optimiser = torch.optim.Adam(model.parameters(), lr=model_config.learning_rate)
    best, best_state, stale = math.inf, None, 0
    history = []
    t0 = time.perf_counter()
    with progress_bar(model_config.max_epochs, "epoch", f"{kind} model") as bar:
        for epoch in range(model_config.max_epochs):
            model.train()
            order = rng.permutation(n_train)
            total = 0.0
            for start in range(0, n_train, model_config.batch_size):
                idx = order[start : start + model_config.batch_size]
                wp, wfut, bld, last, lags, tgt = _model_inputs(train, idx)
                optimiser.zero_grad()
                pred = model(wp, wfut, bld, last, lags, tgt, model_config.teacher_forcing)
                weight = torch.from_numpy(train["mape_weight"][idx]) if loss_name == "mape" else None
                loss = _loss(loss_name, pred, tgt, weight, target_weight)
                loss.backward()
                optimiser.step()
                total += float(loss.detach()) * len(last)
            val_loss = _evaluate_loss(model, val, loss_name, target_weight=target_weight)
            minutes = (time.perf_counter() - t0) / 60
            history.append({"epoch": epoch + 1, f"train_{loss_name}": total / n_train, f"val_{loss_name}": val_loss,
                            "minutes": minutes})  # fmt: skip
            log.info(f"  {kind} epoch {epoch + 1}: train {loss_name.upper()} {total / n_train:.4f}, validation "
                   f"{loss_name.upper()} {val_loss:.4f} ({minutes:.1f} min)")  # fmt: skip
            if val_loss < best:
                best, stale = val_loss, 0
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            else:
                stale += 1
            bar.update(1)
            bar.set_postfix({f"val_{loss_name}": f"{val_loss:.4f}"})
            epoch_s = 60 * (minutes - (history[-2]["minutes"] if len(history) > 1 else 0.0))
            if stale >= model_config.patience or time.perf_counter() + epoch_s > deadline:
                break
    assert best_state is not None
    model.load_state_dict(best_state)
    model.eval()
    info = {
        "history": history,
        "n_train": n_train,
        "n_val": len(val["last"]),
        f"best_val_{loss_name}": best,
        "init_from": config.init_from,
        "minutes": (time.perf_counter() - t0) / 60,
        "weather_features": wf,
        "building_features": int(train["building"].shape[-1]),
        "n_targets": int(train["last"].shape[-1]),
        "lag_features": int(n_lag),
    }
    return model, info


def _evaluate_loss(
    model: Any, w: dict[str, FloatArray], loss: str = "mse", batch: int = 2048, target_weight: Any = None
) -> float:
    """The loss over all of ``w``'s windows (MSE: mean over windows, weighted per target by ``target_weight``;
    MAPE: mean over the scored hours)."""
    import torch

    model.eval()
    if target_weight is None:
        target_weight = torch.ones(w["targets"].shape[-1])
    per_window = w["targets"].shape[1] * float(torch.sum(target_weight))  # the MSE's weighted count in a window
    total, n, scored = 0.0, len(w["last"]), 0
    with torch.no_grad():
        for start in range(0, n, batch):
            idx = np.arange(start, min(n, start + batch))
            wp, wf, bld, last, lags, tgt = _model_inputs(w, idx)
            err = model(wp, wf, bld, last, lags) - tgt
            if loss == "mse":
                total += float(torch.sum(target_weight * err**2)) / per_window
            else:
                weight = torch.from_numpy(w["mape_weight"][idx])
                total += float(torch.sum(weight * torch.abs(err)))
                scored += int(torch.count_nonzero(weight))
    return total / n if loss == "mse" else total / max(scored, 1)


INFERENCE_THREADS = 2
"""torch's threads for ``predict``, whatever the machine or the process set before: torch's float32 sums depend on
how many threads share them (a zone's year of forecasts moves by up to 6e-4 kWh between 1 and 2 threads), so a
fixed count makes the same weights give the same forecasts on every machine and in every process."""


def predict(model: Any, w: dict[str, FloatArray], batch: int = 4096) -> FloatArray:
    """(N, H, K) predictions in physical units, computed on ``INFERENCE_THREADS`` threads (the caller's thread
    count is restored after)."""
    import torch

    model.eval()
    out = []
    threads = torch.get_num_threads()
    torch.set_num_threads(INFERENCE_THREADS)
    try:
        with torch.no_grad():
            for start in range(0, len(w["last"]), batch):
                idx = np.arange(start, min(len(w["last"]), start + batch))
                wp, wf, bld, last, lags, _ = _model_inputs(w, idx)
                out.append(model(wp, wf, bld, last, lags).numpy())
    finally:
        torch.set_num_threads(threads)
    pred = np.concatenate(out).astype(np.float64)
    return np.asarray(pred * w["target_std"][:, None, :] + w["target_mean"][:, None, :])


def save_weights(path: Path, kind: str, model: Any, model_config: Any, norm: Normaliser, info: dict[str, Any],
                 metrics: dict[str, Any] | None = None) -> None:  # fmt: skip
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "format": WEIGHTS_FORMAT,
            "kind": kind,
            "state_dict": model.state_dict(),
            "model_config": asdict(model_config),
            "normaliser": asdict(norm),
            "info": info,
            "metrics": metrics or {},
        },
        path,
    )


def load_weights(path: Path) -> tuple[Any, Any, Normaliser, dict[str, Any]]:
    """The model, its config, its normaliser and the stored metadata; a clear error if missing or mismatched."""
    try:
        import torch
    except ImportError as exc:
        raise ConfigError("the seq2seq forecaster needs PyTorch: pip install 'tclflex[forecast]'") from exc
    from tclflex.forecast.seq2seq import LoadModel, ModelConfig, SolarModel

    if not path.is_file():
        raise ConfigError(f"{path}: no forecaster weights; run `tclflex forecast train` to make them")
    try:
        blob = torch.load(path, weights_only=True)
        if blob.get("format") != WEIGHTS_FORMAT:
            raise ValueError(f"format {blob.get('format')!r}, expected {WEIGHTS_FORMAT}")
        config = ModelConfig(**blob["model_config"])
        info = blob["info"]
        model: LoadModel | SolarModel
        if blob["kind"] == "load":
            model = LoadModel(
                info["weather_features"], info["building_features"], info["n_targets"], config, info["lag_features"]
            )
        else:
            model = SolarModel(info["weather_features"], config, info["lag_features"])
        model.load_state_dict(blob["state_dict"])
    except Exception as exc:  # a file of another version or shape, a damaged file, or one holding other objects
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "weights only load failed" in text.lower() or isinstance(exc, pickle.UnpicklingError):
            text = "not a weights file of tensors and plain values (damaged, or made by something else)"
        raise ConfigError(f"{path}: weights do not match this tclflex ({text[:200]}); rerun `tclflex forecast "
                          "train`") from None  # fmt: skip
    model.eval()
    return model, config, Normaliser(**blob["normaliser"]), blob


def trained_on(weights_dir: Path) -> list[dict[str, Any]]:
    """The districts a weights folder records it was trained on (its ``metrics.json``, written by ``tclflex
    forecast train``: name, fingerprint, buildings, hours, train_months; the first member's for an ensemble), or
    [] for weights that record none (the shipped ones, made before the record)."""
    import json

    sets = weight_sets(weights_dir)
    for metrics in ([sets[0] / "metrics.json"] if sets else []) + [weights_dir / "metrics.json"]:
        try:
            districts = json.loads(metrics.read_text()).get("districts", [])
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(districts, list) and districts:
            return [d for d in districts if isinstance(d, dict)]
    return []


def assemble_ensemble(members: list[Path], out_dir: Path) -> str:
    """An ensemble (beyond the paper) of trained weight sets, each copied into ``out_dir/member-<i>``: checked to
    load and to share one loss and one normaliser; its forecast is the members' mean. Returns its model name
    (``seq2seq``, ``seq2seq-mape``); :func:`write_table_ii` scores it."""
    import shutil

    sets = [s for m in members for s in weight_sets(m)]
    if len(sets) < 2:
        raise ConfigError("an ensemble needs at least two weight sets")
    losses: set[str] = set()
    norms: list[Normaliser] = []
    for s in sets:
        for kind in ("load", "solar"):
            _, model_config, norm, _ = load_weights(s / f"{kind}.pt")
            losses.add(model_config.loss)
            norms.append(norm)
    if len(losses) != 1 or any(n != norms[0] for n in norms):
        raise ConfigError(f"the weight sets {[str(s) for s in sets]} mix losses or normalisers: not one model")
    if out_dir.exists() and any(out_dir.iterdir()):
        raise ConfigError(f"{out_dir}: not empty; an ensemble is written into a new folder")
    for i, s in enumerate(sets):
        member = out_dir / f"{MEMBER_PREFIX}{i}"
        member.mkdir(parents=True)
        for name in ("load.pt", "solar.pt", "metrics.json", "table_ii.txt"):
            if (s / name).is_file():
                shutil.copy2(s / name, member / name)
    return model_name(losses.pop())
