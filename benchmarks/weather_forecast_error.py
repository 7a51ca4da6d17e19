"""How close the weather the forecasters read is to the actual weather, by lead (all hours of the year).

    python benchmarks/weather_forecast_error.py [--zones 1,2,3,4]

Two ways of turning the data's 6/12/24 h "prediction" columns into a forecast for each lead 1..12 made at hour t:
``interpolated_weather_forecast`` (row t's columns only, linear in the lead time from the actual at lead 0; what
the forecasters read before weights format 3) and ``weather_forecast`` (the shortest-lead prediction of hour
t+k published by hour t: row t+k-6's 6 h column, row t+k-12's 12 h column). Prints the mean absolute error
against the actual weather at t+k per lead, and for the solar radiations the MAPE over the hours above 5 % of
the series' maximum.
"""

from __future__ import annotations

import argparse

import numpy as np

from tclflex.data import load_zone, schema
from tclflex.forecast.linear import HORIZON_H
from tclflex.forecast.targets import MAPE_FLOOR
from tclflex.forecast.weather import WEATHER_BASE, interpolated_weather_forecast, weather_forecast


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--zones", default="1,2,3,4")
    args = parser.parse_args()
    for zone in (int(z) for z in args.zones.split(",")):
        data = load_zone(zone)
        t = np.arange(24, data.n_hours - HORIZON_H)
        actual = np.stack([data.weather[t + k] for k in range(1, HORIZON_H + 1)], axis=1)
        columns = [schema.WEATHER_COLUMNS.index(c) for c in WEATHER_BASE]
        actual = actual[..., columns]  # (N, 12, 4)
        print(f"zone {zone}: mean absolute error by lead 1..{HORIZON_H}")
        for name, fc in (
            ("interpolated", interpolated_weather_forecast(data, t, HORIZON_H)),
            ("published", weather_forecast(data, t, HORIZON_H)),
        ):
            for v, base in enumerate(WEATHER_BASE):
                err = np.abs(fc[..., v] - actual[..., v])
                line = " ".join(f"{e:6.2f}" for e in err.mean(axis=0))
                extra = ""
                if "Solar" in base:
                    scored = actual[..., v] > MAPE_FLOOR * actual[..., v].max()
                    extra = f"  MAPE {100 * np.mean(err[scored] / actual[..., v][scored]):5.1f} %"
                print(f"  {name:12s} {base:36s} {line}{extra}")


if __name__ == "__main__":
    main()
