"""The whole closed loop of the paper's scheme: one zone-year, and all four zones x 5 seeds.

    python benchmarks/bench_scheme.py [--skip-all] [--mpc]

The paper's configuration (ES on, kappa learned from a perturbed start), oracle forecasts, full year. Prints
the seconds of one pass and their split (simulator, forecasts, QPs, aggregator, parameter learning), then the
wall time of 4 zones x 5 seeds run in one worker process per core. ``--mpc``: instead, full-year passes of zone 1
side by side with learned forecasts: the paper's scheme (configs/paper.toml), the best controller
(configs/mpc_district.toml), configs/mpc_weekly.toml (the same without the district correction and the schedule
forecast) and it tank by tank; ``--cold`` adds its hourly LPs from scratch.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

from tclflex.app.experiment import jobs_for, run_all, run_job
from tclflex.scheme.config import RunConfig, load_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--skip-all", action="store_true", help="only the single pass")
    parser.add_argument("--mpc", action="store_true", help="the best controller's pass against the paper's")
    parser.add_argument("--cold", action="store_true", help="with --mpc: also its LPs from scratch")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    if args.mpc:
        _mpc(args.cold)
        return
    config = RunConfig()
    job = jobs_for(["1"], ["full-year"], 1, None)[0]
    run_job(jobs_for(["1"], ["full-year"], 1, "0:48")[0], config, None, None)  # warm the numba caches
    t0 = time.perf_counter()
    result = run_job(job, config, None, None)
    total = time.perf_counter() - t0
    split = ", ".join(f"{k} {v:.2f} s" for k, v in result["time_split_s"].items())
    print(f"zone 1, seed 0, full year (8,759 h), oracle: {total:.2f} s (target <= 10 s); split: {split}")
    print(f"  score {result['score']:.2f}")
    if args.skip_all:
        return
    jobs = jobs_for(["1", "2", "3", "4"], ["full-year"], 5, None)
    t0 = time.perf_counter()
    results = list(run_all(jobs, config, None, n_workers=os.cpu_count() or 1))
    wall = time.perf_counter() - t0
    print(f"4 zones x 5 seeds, full year: {wall:.1f} s wall with {os.cpu_count()} workers (target <= 300 s); "
          f"{sum(r['seconds'] for _, r in results):.1f} s of passes")  # fmt: skip


def _mpc(cold: bool) -> None:
    folder = Path(__file__).parent.parent / "configs"
    paper, best = load_config(folder / "paper.toml"), load_config(folder / "mpc_district.toml")
    weekly = load_config(folder / "mpc_weekly.toml")
    runs = [("the paper's scheme (paper.toml)", paper), ("the best controller (mpc_district.toml)", best),
            ("mpc_weekly.toml (no district correction, no schedule)", weekly),
            ("mpc_weekly tank by tank over 36 h (mpc_tank_hours = 0)", weekly.replace(mpc_tank_hours=0))]  # fmt: skip
    if cold:
        runs.append(("mpc_weekly, LPs from scratch (mpc_warm_start = false)", weekly.replace(mpc_warm_start=False)))
    job = jobs_for(["1"], ["full-year"], 1, None)[0]
    seconds = []
    for name, config in runs:
        run_job(jobs_for(["1"], ["full-year"], 1, "0:48")[0], config, None, None)  # warm the caches
        t0 = time.perf_counter()
        result = run_job(job, config, None, None)
        seconds.append(time.perf_counter() - t0)
        split = ", ".join(f"{k} {v:.2f} s" for k, v in result["time_split_s"].items())
        ratio = f", {seconds[-1] / seconds[0]:.1f}x the paper's" if len(seconds) > 1 else ""
        print(f"zone 1, seed 0, full year, {name}: {seconds[-1]:.1f} s{ratio} (score {result['score']:.2f}); {split}")
    print(f"  the best controller's pass / the paper's scheme's: {seconds[1] / seconds[0]:.1f}x (target <= 3x)")


if __name__ == "__main__":
    main()
