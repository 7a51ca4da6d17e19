"""Simulator speed: one zone-year with RBC actions, and S = 64 scenarios of a zone-year stepped together.

    python benchmarks/bench_simulator.py [--zone 1] [--repeats 20]

Loading, autosizing and numba's compilation are timed apart from the simulation. Each figure is the best
of ``--repeats`` runs (the machine is shared; the minimum is the least disturbed measurement).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from tclflex.baselines import rbc_actions
from tclflex.data import load_zone
from tclflex.data.protocol import default_hours
from tclflex.sim import build_district, simulate
from tclflex.sim.env import DecentralisedEnv

#: The released 2020 simulator's own step, measured on this kind of machine (issue text): 85 us a step.
RELEASE_SECONDS_PER_ZONE_YEAR = 0.75


def best_of(repeats: int, fn: object) -> float:
    assert callable(fn)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--zone", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--scenarios", type=int, default=64)
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}")

    t0 = time.perf_counter()
    data = load_zone.__wrapped__(args.zone)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    district = build_district(data)
    t_build = time.perf_counter() - t0
    hours = default_hours(district.n_hours)
    actions = rbc_actions(district.data.hour[hours], district.n_buildings)
    t0 = time.perf_counter()
    simulate(district, actions[:2])  # compiles, or loads numba's cache
    t_jit = time.perf_counter() - t0
    print(f"load zone {args.zone} (CSV in tar.xz): {t_load * 1e3:8.1f} ms")
    print(f"build + autosize:              {t_build * 1e3:8.1f} ms")
    print(f"first call (numba compile/cache): {t_jit * 1e3:5.0f} ms")

    n = hours.stop - hours.start
    t_year = best_of(args.repeats, lambda: simulate(district, actions))
    print(
        f"one zone-year ({n} steps, {district.n_buildings} buildings), RBC actions: {t_year * 1e3:.2f} ms "
        f"({t_year / n * 1e6:.3f} us/step; target <= 100 ms; "
        f"{RELEASE_SECONDS_PER_ZONE_YEAR / t_year:.0f}x the release's quoted {RELEASE_SECONDS_PER_ZONE_YEAR} s)"
    )
    rng = np.random.default_rng(0)
    batch = np.ascontiguousarray(actions[None] + rng.uniform(-0.05, 0.05, size=(args.scenarios, *actions.shape)))
    t_batch = best_of(max(3, args.repeats // 4), lambda: simulate(district, batch))
    print(
        f"S = {args.scenarios} scenarios of a zone-year: {t_batch * 1e3:.1f} ms in all, "
        f"{t_batch / args.scenarios * 1e3:.3f} ms per scenario-year (target <= 5 ms)"
    )
    t_rec = best_of(args.repeats, lambda: simulate(district, actions, record=True))
    print(f"one zone-year with the full trace recorded: {t_rec * 1e3:.2f} ms")

    env = DecentralisedEnv(district)
    env.reset(seed=0)
    acts = [np.zeros(sp.shape, dtype=np.float32) for sp in env.action_space]
    t0 = time.perf_counter()
    done = False
    while not done:
        _, _, done, _, _ = env.step(acts)
    t_env = time.perf_counter() - t0
    print(f"Gymnasium DecentralisedEnv, one zone-year step by step: {t_env:.2f} s ({t_env / n * 1e6:.0f} us/step)")


if __name__ == "__main__":
    main()
