"""The model-free baselines' cost: seconds per step and per pass, one thread per process.

    python benchmarks/bench_rl.py [--steps 1000]

Times TD3 (nine agents, the default small networks) and PPO (central) over the first ``--steps`` hours of zone 1,
prints the time per step, and extrapolates to one full-year pass and to the whole set (2 methods x 4 zones x
5 seeds x 2 protocols, run with one worker per core). The measured wall time of the whole set is in the README.
"""

from __future__ import annotations

import argparse
import os
import platform

from tclflex.baselines.rl import RLConfig, run_ppo, run_td3
from tclflex.data import load_zone
from tclflex.sim.evaluate import protocol_district


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    district, _ = protocol_district(load_zone(1), "full-year")
    hours = slice(0, args.steps)
    full, test = 8759, 4319
    passes = 4 * 5  # zones x seeds, per protocol
    total = 0.0
    for name, runner in (("TD3", run_td3), ("PPO", run_ppo)):
        run = runner(district, hours, RLConfig(), 0)
        per_step = run.seconds / args.steps
        extra = f" ({per_step / 9 * 1e3:.2f} ms per agent-step)" if name == "TD3" else ""
        print(f"{name}: {per_step * 1e3:.2f} ms per environment step{extra}; a full-year pass ~{per_step * full:.0f} s")
        total += per_step * passes * (full + test)
    cores = os.cpu_count() or 1
    print(f"whole set (2 methods x 4 zones x 5 seeds x 2 protocols): ~{total / 3600:.2f} CPU-hours, "
          f"~{total / cores / 60:.0f} min with {cores} workers")  # fmt: skip


if __name__ == "__main__":
    main()
