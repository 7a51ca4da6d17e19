"""Where the learned forecasts cost the best controller: its leads 1-12 (the seq2seq models) or 13-36 (the filler).

    python benchmarks/report_forecast_cost.py [--zones 1,2,3,4] [--protocol full-year] [--seed 0]

Runs ``configs/mpc_weekly.toml`` (the receding-horizon LP over 36 h) once per zone with five forecasters:

- ``seq2seq+weekly``: as shipped (leads 1-12 the seq2seq models, 13-36 the mean of a day and a week before);
- ``near-oracle``: the actual no-storage demand at leads 0-12, the weekly filler past them;
- ``near-net-oracle`` / ``near-thermal-oracle``: only the net demand (what the LP plans on) or only the thermal
  loads (what the buildings' QPs read) exact at leads 0-12, the rest (and the temperature) as shipped;
- ``far-oracle``: the seq2seq models at leads 1-12, the actual demand past them;
- ``debiased``: ``seq2seq+weekly`` with each building's leads 1-12 less their mean error over the training (odd)
  months;
- ``oracle``: every lead exact.

The three variants are forecasters of this script, registered by name (``tclflex.forecast.registry.register_model``),
the way a user adds one. Prints each run's score and the zones' means. ``--errors``: instead, the district
forecast's bias and mean absolute error by lead (odd and even months), of ``seq2seq+weekly`` and of
``seq2seq+district+weekly`` (its district total at leads 1-12 corrected) and ``seq2seq+district+schedule+weekly``
(averaged with the schedule forecast) and ``seq2seq+district+schedule+cooling+weekly`` (that forecast's cooling
from the cooling trees), lead 1's error of the non-shiftable and hot-water loads as the seq2seq implies them and as
the schedule forecast takes them, of the cooling electricity as the seq2seq and the cooling trees forecast it,
and, per lead 1-12, the least-squares blend of the seq2seq with persistence fitted on the odd months, with its error
on the even ones.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from tclflex.app.experiment import jobs_for, run_job
from tclflex.data import DistrictData
from tclflex.forecast.base import (
    WEEKLY_LAGS_H,
    Forecaster,
    LaggedBeyondHorizon,
    OracleForecaster,
    no_storage_net_kwh,
)
from tclflex.forecast.learned import Seq2SeqForecaster
from tclflex.forecast.registry import ForecasterSpec, register_model
from tclflex.scheme.config import load_config

NEAR_H = 13  # leads 0..12: lead 0 the metered hour, 1..12 the seq2seq models'


class Spliced:
    """``near``'s net demand and loads at leads 0..12, ``far``'s past them; ``near``'s outdoor temperature."""

    def __init__(self, near: Forecaster, far: Forecaster) -> None:
        self.near, self.far = near, far

    def net_demand_kwh(self, hour: int, horizon: int) -> np.ndarray:
        out = np.array(self.near.net_demand_kwh(hour, horizon))
        if horizon > NEAR_H:
            out[:, NEAR_H:] = self.far.net_demand_kwh(hour, horizon)[:, NEAR_H:]
        return out

    def thermal_loads_kwh(self, hour: int, horizon: int) -> np.ndarray:
        out = np.array(self.near.thermal_loads_kwh(hour, horizon))
        if horizon > NEAR_H:
            out[:, NEAR_H:] = self.far.thermal_loads_kwh(hour, horizon)[:, NEAR_H:]
        return out

    def outdoor_temperature_c(self, hour: int, horizon: int) -> np.ndarray:
        return np.asarray(self.near.outdoor_temperature_c(hour, horizon))


class Debiased:
    """``seq2seq+weekly`` with each building's net demand at leads 1..12 less its mean error over the training
    (odd) months of the full data."""

    def __init__(self, data: DistrictData, full: DistrictData) -> None:
        self.inner = LaggedBeyondHorizon(Seq2SeqForecaster(data, full), data, full, WEEKLY_LAGS_H)
        on_full = Seq2SeqForecaster(full, full)
        actual = no_storage_net_kwh(full)  # (H, B)
        origins = np.flatnonzero(full.month[: full.n_hours - NEAR_H] % 2 == 1)
        errors = [on_full.net_demand_kwh(int(t), NEAR_H) - actual[t : t + NEAR_H].T for t in origins]
        self.bias_kwh = np.mean(errors, axis=0)  # (B, 13); lead 0 is exact

    def net_demand_kwh(self, hour: int, horizon: int) -> np.ndarray:
        out = np.array(self.inner.net_demand_kwh(hour, horizon))
        m = min(horizon, NEAR_H)
        out[:, 1:m] -= self.bias_kwh[:, 1:m]
        return out

    def thermal_loads_kwh(self, hour: int, horizon: int) -> np.ndarray:
        return np.asarray(self.inner.thermal_loads_kwh(hour, horizon))

    def outdoor_temperature_c(self, hour: int, horizon: int) -> np.ndarray:
        return np.asarray(self.inner.outdoor_temperature_c(hour, horizon))


def _near_oracle(data: DistrictData, full: DistrictData, spec: ForecasterSpec) -> Forecaster:
    weekly = LaggedBeyondHorizon(Seq2SeqForecaster(data, full), data, full, WEEKLY_LAGS_H)
    return Spliced(OracleForecaster(data), weekly)


class _Parts:
    """``net``'s net demand, ``thermal``'s loads, ``shipped``'s outdoor temperature."""

    def __init__(self, net: Forecaster, thermal: Forecaster, shipped: Forecaster) -> None:
        self.net, self.thermal, self.shipped = net, thermal, shipped

    def net_demand_kwh(self, hour: int, horizon: int) -> np.ndarray:
        return np.asarray(self.net.net_demand_kwh(hour, horizon))

    def thermal_loads_kwh(self, hour: int, horizon: int) -> np.ndarray:
        return np.asarray(self.thermal.thermal_loads_kwh(hour, horizon))

    def outdoor_temperature_c(self, hour: int, horizon: int) -> np.ndarray:
        return np.asarray(self.shipped.outdoor_temperature_c(hour, horizon))


def _near_net_oracle(data: DistrictData, full: DistrictData, spec: ForecasterSpec) -> Forecaster:
    weekly = LaggedBeyondHorizon(Seq2SeqForecaster(data, full), data, full, WEEKLY_LAGS_H)
    return _Parts(Spliced(OracleForecaster(data), weekly), weekly, weekly)


def _near_thermal_oracle(data: DistrictData, full: DistrictData, spec: ForecasterSpec) -> Forecaster:
    weekly = LaggedBeyondHorizon(Seq2SeqForecaster(data, full), data, full, WEEKLY_LAGS_H)
    return _Parts(weekly, Spliced(OracleForecaster(data), weekly), weekly)


def _far_oracle(data: DistrictData, full: DistrictData, spec: ForecasterSpec) -> Forecaster:
    return Spliced(Seq2SeqForecaster(data, full), OracleForecaster(data))


def _debiased(data: DistrictData, full: DistrictData, spec: ForecasterSpec) -> Forecaster:
    return Debiased(data, full)


def _component_errors(data: DistrictData, odd: np.ndarray) -> None:
    """Lead 1's mean absolute error of the district's non-shiftable and hot-water electricity, even months: as the
    seq2seq implies it (its total less its cooling over the COP and its hot water over the heater's efficiency) and
    as the schedule forecast takes it (the same hour one and two weeks before)."""
    from tclflex.core.physics import carnot_cop
    from tclflex.data import schema
    from tclflex.forecast.learned import predict_all_hours
    from tclflex.forecast.schedule import SCHEDULE_LAGS_H, lagged_mean

    pred = predict_all_hours(data)  # (H, B, 12, 4): total, cooling, hot water, solar
    b = data.buildings
    heater = np.array([x.heater_efficiency for x in b])
    cop = carnot_cop(
        data.weather_series(schema.OUTDOOR_TEMPERATURE)[:, None],
        np.array([x.heat_pump_technical_efficiency for x in b])[None, :],
        np.array([x.heat_pump_t_target_cooling_c for x in b])[None, :],
    )
    t = np.arange(24, data.n_hours - 36)[~odd]  # the origins of ``_errors``, even months
    s = t + 1
    ns, dhw = data.building_series(schema.NON_SHIFTABLE), data.building_series(schema.DHW_LOAD) / heater
    cooling, hot_water = np.maximum(pred[t, :, 0, 1], 0.0) / cop[s], np.maximum(pred[t, :, 0, 2], 0.0) / heater
    implied_ns = pred[t, :, 0, 0] - cooling - hot_water
    lag_ns = lagged_mean(ns, t, 1, SCHEDULE_LAGS_H)[:, :, 0]
    lag_dhw = lagged_mean(dhw, t, 1, SCHEDULE_LAGS_H)[:, :, 0]

    def mae(forecast: np.ndarray, actual: np.ndarray) -> float:
        return float(np.abs(forecast.sum(axis=1) - actual.sum(axis=1)).mean())

    print(f"  lead 1, even months: non-shiftable {mae(implied_ns, ns[s]):.2f} kWh as seq2seq implies it, "
          f"{mae(lag_ns, ns[s]):.2f} from lags {SCHEDULE_LAGS_H}; hot water {mae(hot_water, dhw[s]):.2f} and "
          f"{mae(lag_dhw, dhw[s]):.2f}")  # fmt: skip
    from tclflex.forecast.learned import cooling_trees_all_hours, training_months
    from tclflex.forecast.weights import shipped_weights_dir

    trees = cooling_trees_all_hours(data, pred, training_months(shipped_weights_dir()))
    actual = data.building_series(schema.COOLING_LOAD)[s] / cop[s]
    top = actual.sum(axis=1) >= np.quantile(actual.sum(axis=1), 0.95)  # the 5 % of hours with most cooling
    for name, forecast in (
        ("seq2seq", cooling),
        ("the cooling trees", None if trees is None else trees[t, :, 0] / cop[s]),
    ):
        if forecast is None:
            continue
        error = forecast.sum(axis=1) - actual.sum(axis=1)
        print(f"  lead 1, even months, the district's cooling electricity, {name}: MAE {np.abs(error).mean():.2f} kWh; "
              f"the top 5 % of hours: MAE {np.abs(error[top]).mean():.2f}, bias {error[top].mean():+.2f}")  # fmt: skip


def _errors(zone: int) -> None:
    from tclflex.data import load_zone
    from tclflex.forecast.registry import make_forecaster

    data = load_zone(zone)
    actual = no_storage_net_kwh(data).sum(axis=1)
    horizon = 36
    origins = np.arange(24, data.n_hours - horizon)
    target = np.stack([actual[t : t + horizon] for t in origins])
    odd = data.month[origins] % 2 == 1
    leads = [1, 2, 4, 8, 12, 13, 18, 24, 35]
    print(f"zone {zone}: the district's mean no-storage load {actual.mean():.1f} kWh")
    _component_errors(data, odd)
    names = ("seq2seq+weekly", "seq2seq+district+weekly", "seq2seq+district+schedule+weekly")
    for name in (*names, "seq2seq+district+schedule+cooling+weekly"):
        forecaster = make_forecaster(name, data, data)
        forecast = np.stack([forecaster.net_demand_kwh(int(t), horizon).sum(axis=0) for t in origins])
        error = forecast - target
        for months_name, months in (("odd", odd), ("even", ~odd)):
            bias, mae = error[months].mean(axis=0), np.abs(error[months]).mean(axis=0)
            print(f"  {name}, {months_name} months, leads {leads}: bias {np.round(bias[leads], 1).tolist()} kWh, "
                  f"MAE {np.round(mae[leads], 1).tolist()} kWh; leads 1-12 {mae[1:NEAR_H].mean():.2f}")  # fmt: skip
        if name != "seq2seq+weekly":
            continue
        persistence = np.repeat(actual[origins][:, None], NEAR_H, axis=1)
        blends = []
        for lead in range(1, NEAR_H):
            x = np.stack([forecast[:, lead], persistence[:, lead]], axis=1)
            w = np.linalg.lstsq(x[odd], target[odd, lead], rcond=None)[0]
            mae = np.abs(x[~odd] @ w - target[~odd, lead]).mean()
            blends.append(f"{lead}: {w[0]:.2f}/{w[1]:.2f} -> {mae:.1f}")
        print(f"  seq2seq/persistence weights per lead (odd months) -> even months' MAE [kWh]: {'; '.join(blends)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--zones", default="1,2,3,4")
    parser.add_argument("--protocol", default="full-year", choices=["full-year", "test-split"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--errors", action="store_true", help="the forecasts' errors by lead, no runs")
    parser.add_argument("--forecasters", default="seq2seq+weekly,near-oracle,far-oracle,debiased,oracle")
    args = parser.parse_args()
    if args.errors:
        for zone in args.zones.split(","):
            _errors(int(zone))
        return
    register_model("near-oracle", _near_oracle)
    register_model("near-net-oracle", _near_net_oracle)
    register_model("near-thermal-oracle", _near_thermal_oracle)
    register_model("far-oracle", _far_oracle)
    register_model("debiased", _debiased)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    print(f"commit {commit}, {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    config = load_config(Path(__file__).parent.parent / "configs" / "mpc_weekly.toml")
    names = tuple(args.forecasters.split(","))
    scores: dict[str, list[float]] = {name: [] for name in names}
    for zone in args.zones.split(","):
        job = jobs_for([zone], [args.protocol], args.seed + 1, None)[args.seed]
        for name in names:
            t0 = time.perf_counter()
            result = run_job(job, config.replace(forecaster=name), None, None)
            scores[name].append(float(result["score"]))
            print(f"zone {zone}, {args.protocol}, seed {args.seed}, {name}: {result['score']:.2f} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
    for name in names:
        print(f"mean over zones {args.zones}, {name}: {np.mean(scores[name]):.2f}")


if __name__ == "__main__":
    main()
