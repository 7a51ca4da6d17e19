"""A probe for the forecaster issue: how low can Table II's MAPE go for the hot-water and total loads?

    python benchmarks/probe_forecast_mape.py [--target hot-water|total] [--leads 1,3,6,9,12] [--ridge 1.0]

Per building and lead k, a linear model of the value at t+k on: the day-type x hour-of-day of t+k (one-hot),
the values at t, t-1, t-2 and at t+k-24, -48, -168, -336, the outdoor temperature at t+k, the season (sin/cos of
the day of the year). Fitted on the odd months, scored on the even months with Table II's MAPE over the hours
whose actual exceeds 5 % of the series' maximum (here the whole year's maximum; Table II takes the even months'),
twice: by least squares (ridge), and for the MAPE itself (iteratively
reweighted least squares on the scored hours of the odd months: weights 1 / (y |residual|)). The series are the
data's own (no forecasts), the temperature the actual one: only the shape of the series is probed, not a
deployable forecaster. Prints the mean over buildings (hot water: the buildings that have a hot-water load).
"""

from __future__ import annotations

import argparse

import numpy as np
from numpy.typing import NDArray

from tclflex.data import DistrictData, load_zone, schema
from tclflex.forecast.features import total_load_kwh
from tclflex.forecast.linear import design, fit_mape
from tclflex.forecast.targets import MAPE_FLOOR

FloatArray = NDArray[np.float64]


def target_series(zone: int, target: str) -> tuple[FloatArray, DistrictData]:
    data = load_zone(zone)
    if target == "hot-water":
        return np.asarray(data.building_series(schema.DHW_LOAD)), data
    return total_load_kwh(data), data  # P_total of Eq. (3): the load before PV


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--target", choices=("hot-water", "total"), default="hot-water")
    parser.add_argument("--leads", default="1,2,3,4,5,6,7,8,9,10,11,12")
    parser.add_argument("--ridge", type=float, default=1.0)
    args = parser.parse_args()
    leads = [int(v) for v in args.leads.split(",")]
    scores: dict[str, list[float]] = {"least squares": [], "MAPE (IRLS)": []}
    for zone in (1, 2, 3, 4):
        series, data = target_series(zone, args.target)
        month = data.month
        temperature_c = data.weather_series(schema.OUTDOOR_TEMPERATURE)  # the actual one
        t = np.arange(400, series.shape[0] - max(leads) - 1)
        even = month[t] % 2 == 0
        for b in range(series.shape[1]):
            x = series[:, b]
            if x.max() <= 0:
                continue
            per_lead: dict[str, list[float]] = {name: [] for name in scores}
            for k in leads:
                a, y = design(x, data, t, k, temperature_c[t + k]), x[t + k]
                scored = y > MAPE_FLOOR * x.max()
                train, test = scored & ~even, scored & even
                for name, mape in (("least squares", False), ("MAPE (IRLS)", True)):
                    rows = train if mape else ~even
                    w = fit_mape(a[rows], y[rows], args.ridge, 30 if mape else 0)
                    per_lead[name].append(100 * float(np.mean(np.abs(a[test] @ w - y[test]) / y[test])))
            for name in scores:
                scores[name].append(float(np.mean(per_lead[name])))
        print(f"zone {zone} done", flush=True)
    for name, values in scores.items():
        v = np.array(values)
        summary = f"MAPE {v.mean():.2f} +- {v.std():.2f} % over {v.size} buildings"
        print(f"{args.target}, {name}: {summary} (leads {args.leads})")


if __name__ == "__main__":
    main()
