"""Leave one zone out: do the learned forecasters, and the best controller on them, transfer to a district they
were not trained on?

    python benchmarks/transfer.py --out DIR [--zones 4,1,...] [--train-minutes 15] [--tune-minutes 8]

For each held-out zone Z: the seq2seq models are trained from scratch on the other three zones' odd months
(``tclflex forecast train --zones``, a budget of ``--train-minutes``), then fine-tuned on Z's own odd months from
there (``--init-from``, ``--tune-minutes``). Scored on Z's even months (Table II's MAPE per target) beside the
shipped models (trained on all four zones, Z's odd months included: the home-zone figure), and the best
controller (``configs/mpc_weekly.toml``: the receding-horizon LP with the seq2seq forecasts, weekly beyond 12 h)
run on Z's test split, seed 0, with each of the three weight sets. Writes DIR/transfer.json and prints a
Markdown table; the weights of each fold stay in DIR/zone{Z}/.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

from tclflex.app.experiment import jobs_for, run_job
from tclflex.app.provenance import source_commit
from tclflex.data import ZONES, load_zone
from tclflex.forecast.evaluation import score, seq2seq_predictor
from tclflex.forecast.learned import district_series
from tclflex.forecast.train import SOLAR_MODEL, TrainConfig
from tclflex.forecast.weights import shipped_weights_dir
from tclflex.forecast.workflow import train_forecasters
from tclflex.scheme.config import load_config

TARGETS = ("total_load_kwh", "cooling_load_kwh", "dhw_load_kwh", "solar_w_per_kw")


def table_ii(zone: int, weights: Path) -> dict[str, float]:
    """Each target's MAPE [%] on the zone's even months."""
    series = [district_series(load_zone(zone), weights)]
    scores = score(series, {"seq2seq": seq2seq_predictor(weights)})["seq2seq"]
    return {t: 100 * scores[t]["mape"]["mean"] for t in TARGETS}


def control(zone: int, weights: Path | None, hours: str | None) -> float:
    """The best controller's score on the zone's test split (or those of its hours), seed 0."""
    config = load_config("mpc_weekly").replace(forecast_weights=str(weights) if weights else "")
    job = jobs_for([str(zone)], ["test-split"], 1, hours)[0]
    return float(run_job(job, config, None, None)["score"])


def fold(zone: int, out: Path, train_minutes: float, tune_minutes: float, windows: int, hours: str | None,
         ) -> dict[str, Any]:  # fmt: skip
    others = tuple(z for z in ZONES if z != zone)
    minus, tuned = out / f"zone{zone}" / "three_zones", out / f"zone{zone}" / "fine_tuned"
    t0 = time.perf_counter()
    if not (minus / "load.pt").is_file():
        train_forecasters(
            minus, TrainConfig(zones=others, max_minutes=train_minutes, seed=0, max_train_windows=windows)
        )
    train_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    if not (tuned / "load.pt").is_file():
        rate = {"learning_rate": 3e-4}
        solar = {**SOLAR_MODEL, "loss": "mse", **rate}
        config = TrainConfig(zones=(zone,), init_from=str(minus), max_minutes=tune_minutes, seed=0,
                             max_train_windows=windows, load={"loss": "mse", **rate}, solar=solar)  # fmt: skip
        train_forecasters(tuned, config)
    tune_s = time.perf_counter() - t0
    home = shipped_weights_dir("seq2seq")
    row: dict[str, Any] = {"zone": zone, "train_minutes": train_s / 60, "tune_minutes": tune_s / 60}
    for name, weights in (("home", home), ("unseen", minus), ("fine_tuned", tuned)):
        row[name] = {
            "mape_percent": table_ii(zone, weights),
            "score": control(zone, weights if name != "home" else None, hours),
        }
        print(f"zone {zone}, {name}: {row[name]}", flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--zones", default="4,1,2,3", help="the held-out zones, in this order")
    parser.add_argument("--train-minutes", type=float, default=15.0)
    parser.add_argument("--tune-minutes", type=float, default=8.0)
    parser.add_argument("--max-windows", type=int, default=0, help="train on at most this many windows (smoke runs)")
    parser.add_argument("--control-hours", help="score the controller on these test-split hours only (smoke runs)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "transfer.json"
    done = json.loads(path.read_text()) if path.is_file() else {"rows": []}
    done["meta"] = {"command": "python benchmarks/transfer.py " + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in
                                                                          vars(args).items()),
                    "commit": source_commit(), "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
                    f"{platform.python_version()}"}  # fmt: skip
    for zone in (int(z) for z in args.zones.split(",")):
        if any(r["zone"] == zone for r in done["rows"]):
            continue
        done["rows"].append(
            fold(zone, args.out, args.train_minutes, args.tune_minutes, args.max_windows, args.control_hours)
        )
        path.write_text(json.dumps(done, indent=2))
    print("| held-out zone | forecasts | total load | cooling | hot water | solar | control score (test split) |")
    print("|---|---|---|---|---|---|---|")
    for r in done["rows"]:
        for name, label in (("home", "shipped (trained on all four)"), ("unseen", "three other zones"),
                            ("fine_tuned", "three others + its odd months")):  # fmt: skip
            m = r[name]["mape_percent"]
            print(f"| {r['zone']} | {label} | " + " | ".join(f"{m[t]:.1f} %" for t in TARGETS)
                  + f" | {r[name]['score']:.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
