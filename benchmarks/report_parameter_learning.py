"""Parameter learning (Eq. (10)) over a year of one zone: parameter errors, prediction error, clipping.

    python benchmarks/report_parameter_learning.py [--zone 1] [--seed 0] [--days 365] [--estimator least-squares]

clip_* is the share of the tank energy asked for that was not delivered; act_* the share of tank-hours whose
action was clipped by more than 1 % and 0.01 kWh.

The building controllers start from kappa ~ Uniform(0.8, 1.2) x the truth (seeded), follow the paper's
initial aggregator (oracle forecasts), and update kappa once a day by Adagrad (learning rate 0.01), or with
``--estimator least-squares`` by fitting Eq. (8) to the day's hours (``parameters.least_squares_parameters``). The same
run with the initial kappa kept (no learning) gives the clipping to compare with, hour for hour. Printed per
30-day period: the mean relative error of each parameter over the buildings that have it, the day's
prediction RMSE of the metered electricity (Eq. (8)) with the kappa of that day, and the share of the tank
energy asked for that the physics did not deliver (clipped), with and without learning.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tclflex.control.parameters import PARAMETER_NAMES, ModelParameters
from tclflex.data import load_zone
from tclflex.forecast.base import OracleForecaster
from tclflex.scheme.tracking import controllers_for, moving_average_requests, track_requests, true_parameters
from tclflex.sim.evaluate import protocol_district

SHORT = ("eta_tech", "T_target", "cool_cap", "cool_loss", "heater_eff", "dhw_cap", "dhw_loss")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--zone", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--days", type=int, default=365)
    parser.add_argument("--period", type=int, default=30, help="days per printed row")
    parser.add_argument("--estimator", choices=["adagrad", "least-squares"], default="adagrad")
    args = parser.parse_args()
    district, _ = protocol_district(load_zone(args.zone), "full-year")
    truth = true_parameters(district).values
    initial = ModelParameters.perturbed(truth, np.random.default_rng(args.seed))
    hours = slice(0, min(24 * args.days, district.n_hours - 1))
    requests = moving_average_requests(district)
    forecaster = OracleForecaster(district.data)
    t0 = time.perf_counter()
    learning = controllers_for(district, initial, estimator=args.estimator)
    learned = track_requests(district, learning, requests, forecaster, hours)
    elapsed = time.perf_counter() - t0
    fixed = track_requests(district, controllers_for(district, initial, learn=False), requests, forecaster, hours)
    has = np.column_stack([np.ones((district.n_buildings, 4), dtype=bool), np.repeat(district.has_tank[:, 1:], 3, 1)])
    assert len(SHORT) == len(PARAMETER_NAMES)
    print(f"zone {args.zone}, seed {args.seed}, {args.estimator}, {len(learned.learning_log)} daily updates "
          f"({elapsed:.1f} s)")  # fmt: skip
    print("mean |kappa / kappa_true - 1| over the buildings that have the parameter, at the start of each period")
    head = (
        f"{'days':>9} "
        + " ".join(f"{s:>10}" for s in SHORT)
        + f" {'rmse_kWh':>9} {'clip_learn':>10} {'clip_fixed':>10}"
    )
    print(head)
    log = learned.learning_log
    for first in range(0, len(log), args.period):
        last = min(first + args.period, len(log))
        err = np.abs(log[first].parameters / truth - 1)
        per = [err[:, j][has[:, j]].mean() for j in range(len(SHORT))]
        rmse = np.mean([e.prediction_rmse_kwh.mean() for e in log[first:last]])
        span = slice(24 * first, 24 * last)
        shares = (
            learned.clipped_energy_share(span),
            fixed.clipped_energy_share(span),
            learned.clipped_action_share(span),
            fixed.clipped_action_share(span),
        )
        row = f"{first:>4}-{last - 1:<4} " + " ".join(f"{100 * x:>9.1f}%" for x in per) + f" {rmse:>9.3f}"
        print(row + " ".join(f" {100 * x:>8.2f}%" for x in shares))
    err = np.abs(learned.learning_log[-1].parameters / truth - 1)
    print(
        "after the last update: "
        + ", ".join(f"{s} {100 * err[:, j][has[:, j]].mean():.1f}%" for j, s in enumerate(SHORT))
    )
    hours_share = learned.clipped[:, district.has_tank].mean()
    hours_fixed = fixed.clipped[:, district.has_tank].mean()
    print(
        f"tank-hours with any clipping (> 1e-9 kWh): learned {100 * hours_share:.1f}%, fixed {100 * hours_fixed:.1f}%"
    )
    print(f"clipped energy share over the run: learned {100 * learned.clipped_energy_share():.2f}%, "
          f"fixed {100 * fixed.clipped_energy_share():.2f}%")  # fmt: skip


if __name__ == "__main__":
    main()
