"""Scale: seconds per hourly control step and memory for N = 1,000 / 10,000 / 100,000 buildings, per backend.

    python benchmarks/bench_scale.py [--sizes 1000,10000,100000] [--backends local,processes,ray]
                                     [--aggregators filter,mpc] [--steps 24] [--year N] [--forecaster-cost]
                                     [--es-population P]

Each (N, backend) runs in a fresh process: load the synthetic district (generated once per N, seed 0, into a
temporary folder), start the backend (local: one shard, numba on every core; processes and ray: one shard per
core, one numba thread each), warm up over 3 hours, then time ``--steps`` hourly steps (oracle forecasts, the
paper's initial policy, fixed apportioning) from hour 4,000. Prints the seconds per step and their split
(the coordinator's aggregator; the slowest shard's expansion + report, requests, QPs, simulator; the rest:
messages and waiting), the backend's start-up, the peak resident memory of every process, and the pickled
size of one shard's messages. ``--aggregators filter,mpc`` runs each (N, backend) with the paper's filter and
with ``tclflex scale --aggregator mpc`` (the receding-horizon LP over the batteries pooled by base building and
shift, its defaults) side by side, and prints the ratio of their steps (the mpc's start-up, the RBC over the
training months for its cost reference, is timed apart). ``--year N`` also runs a whole year (8,759 steps) of N
buildings on the local backend. ``--forecaster-cost`` times the shipped seq2seq models per building-step
(features + inference), which this benchmark's loop does not use (oracle forecasts). ``--es-population P`` also
times one offline ES generation per (N, backend): P perturbations of the policy run as P scenarios of one
training day.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def child(n: int, backend: str, folder: str, steps: int, start: int, population: int, aggregator: str) -> None:
    import numpy as np

    from tclflex.aggregator import es
    from tclflex.aggregator.policy import ClassPolicyLayout
    from tclflex.scale import synth
    from tclflex.scale.backends import make_backend
    from tclflex.scale.job import ScaleJob, mpc_groups
    from tclflex.scale.run import es_generation, mpc_builder, rbc_training_reference, run_district, training_day_starts
    from tclflex.scale.shard import ScaleConfig

    district = synth.load(folder)
    config = ScaleConfig()
    cores = os.cpu_count() or 1
    shards = 1 if backend == "local" else cores
    c0 = time.perf_counter()
    b = make_backend(backend, district, shards, config, threads_per_worker=1, ray_num_cpus=cores)
    started = time.perf_counter() - c0
    n_classes = len(district.base.names)
    theta = ClassPolicyLayout(config.horizon_h, district.base_index, district.share_weight, n_classes).initial_theta()
    reference_s = None
    try:
        builder = None
        if aggregator == "mpc":
            c3 = time.perf_counter()
            reference = rbc_training_reference(b)
            reference_s = time.perf_counter() - c3
            job = ScaleJob()
            groups = mpc_groups(district, job.mpc_groups)
            builder = mpc_builder(reference, job.mpc_horizon_h, groups, None, np.random.default_rng(0), False,
                                  tank_hours=job.mpc_tank_hours)  # fmt: skip
        run_district(b, config, slice(start - 3, start), n_classes, aggregator=builder)  # warm-up (compilation)
        c1 = time.perf_counter()
        run = run_district(b, config, slice(start, start + steps), n_classes, aggregator=builder)
        wall = time.perf_counter() - c1
        es_s = None
        if population:
            day = int(training_day_starts(district.base.month, 1)[0])
            es_config = es.ESConfig(learning_rate=0.001, sigma=0.001, population=population, antithetic=True)
            c2 = time.perf_counter()
            es_generation(
                b, config, es.init(theta), es_config, np.random.default_rng(0), slice(day, day + 24), n_classes
            )
            es_s = time.perf_counter() - c2
    finally:
        b.close()
    memory = run.peak_memory_bytes
    total = memory["coordinator"][0] + (sum(memory["shards"]) if backend != "local" else 0)
    print(
        json.dumps(
            {
                "n": n,
                "backend": backend,
                "aggregator": aggregator,
                "reference_s": reference_s,
                "shards": shards,
                "start_s": started,
                "wall_s": wall,
                "steps": steps,
                "per_step": run.seconds_per_step,
                "memory_total_bytes": total,
                "memory": memory,
                "message_bytes": run.message_bytes,
                "score": float(np.asarray(run.scores)[0]),
                "es_generation_s": es_s,
                "population": population,
            }
        )
    )


def year(n: int, folder: str) -> None:
    from tclflex.scale import synth
    from tclflex.scale.backends import make_backend
    from tclflex.scale.run import run_district
    from tclflex.scale.shard import ScaleConfig

    district = synth.load(folder)
    config = ScaleConfig()
    n_classes = len(district.base.names)
    b = make_backend("local", district, 1, config)
    c0 = time.perf_counter()

    def progress(done: int, total: int) -> None:
        if done % (24 * 30) == 0:
            print(f"  hour {done}/{total}: {time.perf_counter() - c0:.0f} s", file=sys.stderr, flush=True)

    try:
        run = run_district(b, config, slice(0, district.n_hours - 1), n_classes, progress=progress)
    finally:
        b.close()
    wall = time.perf_counter() - c0
    print(f"a year of {n} buildings, local backend: {wall:.0f} s ({wall / (district.n_hours - 1):.3f} s per step), "
          f"score {float(run.scores[0]):.2f}, peak memory {run.peak_memory_bytes['coordinator'][0] / 2**20:.0f} MiB, "
          f"QPs not optimal {run.qp_not_optimal}")  # fmt: skip


def forecaster_cost() -> None:
    import numpy as np

    from tclflex.data import load_zone
    from tclflex.forecast.evaluation import seq2seq_predictor
    from tclflex.forecast.features import building_stats, zone_series
    from tclflex.forecast.weights import shipped_weights_dir

    data = load_zone(1)
    series = zone_series(data, 0, building_stats(data, 0))
    predict = seq2seq_predictor(shipped_weights_dir())
    hours = np.arange(4000, 4024)
    t = np.repeat(hours, data.n_buildings)
    bb = np.tile(np.arange(data.n_buildings), hours.size)
    predict(series, t[:9], bb[:9])  # warm-up
    c0 = time.perf_counter()
    predict(series, t, bb)
    per = (time.perf_counter() - c0) / t.size
    print(f"learned forecasters (seq2seq load + solar, features included), batches of {t.size}: "
          f"{1e3 * per:.2f} ms per building-step -> {10_000 * per:.1f} s per step for 10,000 buildings "
          "on this machine (not part of the loop timed above)")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="1000,10000,100000")
    parser.add_argument("--backends", default="local,processes,ray")
    parser.add_argument("--aggregators", default="filter", help="filter, mpc or both, comma-separated")
    parser.add_argument("--steps", type=int, default=24)
    parser.add_argument("--start", type=int, default=4000)
    parser.add_argument("--year", type=int, default=0, help="also a whole year of this many buildings (local)")
    parser.add_argument("--forecaster-cost", action="store_true")
    parser.add_argument("--es-population", type=int, default=0, help="also time one ES generation per run")
    parser.add_argument("--child", nargs=4, metavar=("N", "BACKEND", "DIR", "AGG"), help=argparse.SUPPRESS)
    parser.add_argument("--year-child", nargs=2, metavar=("N", "DIR"), help=argparse.SUPPRESS)
    parser.add_argument("--district", metavar="DIR", help="use this synthetic district (tclflex data synth) for --year")
    args = parser.parse_args()
    if args.year_child:
        year(int(args.year_child[0]), args.year_child[1])
        return
    if args.district and args.year:
        year(args.year, args.district)
        return
    if args.child:
        child(int(args.child[0]), args.child[1], args.child[2], args.steps, args.start, args.es_population,
              args.child[3])  # fmt: skip
        return
    from tclflex.scale import synth

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    sizes = [int(x) for x in args.sizes.split(",") if x]
    if args.year and args.year not in sizes:
        sizes.append(args.year)
    with tempfile.TemporaryDirectory() as tmp:
        folders = {}
        for n in sizes:
            c0 = time.perf_counter()
            district = synth.generate(n, 0)
            folders[n] = str(synth.save(district, Path(tmp) / f"n{n}"))
            size = (Path(folders[n]) / synth.SPEC_FILE).stat().st_size
            print(f"N = {n}: generated and sized in {time.perf_counter() - c0:.1f} s, stored in {size / 2**20:.1f} MiB")
        rows = []
        for n in [x for x in sizes if str(x) in args.sizes.split(",")]:
            for backend, aggregator in itertools.product(args.backends.split(","), args.aggregators.split(",")):
                cmd = [sys.executable, __file__, "--steps", str(args.steps), "--start", str(args.start),
                       "--es-population", str(args.es_population), "--child", str(n), backend, folders[n],
                       aggregator]  # fmt: skip
                proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
                lines = [x for x in proc.stdout.splitlines() if x.startswith("{")]
                if proc.returncode != 0 or not lines:
                    print(f"N = {n}, {backend}, {aggregator}: FAILED\n{proc.stderr[-2000:]}")
                    continue
                r = json.loads(lines[-1])
                rows.append(r)
                p = r["per_step"]
                print(
                    f"N = {n:>6}, {backend:<9} x {r['shards']}, {aggregator:<6}: {p['wall']:.4f} s per step "
                    f"(aggregator {p['aggregator']:.4f}, slowest shard {p['shards']:.4f} = expand+report "
                    f"{p['expand_and_report']:.4f} + requests {p['requests']:.4f} + QPs {p['qp']:.4f} + simulator "
                    f"{p['simulator']:.4f}; messages and waiting {p['overhead']:.4f}); start {r['start_s']:.1f} s; "
                    f"peak memory {r['memory_total_bytes'] / 2**20:.0f} MiB; messages per shard and step: report "
                    f"{r['message_bytes']['report']} B, command {r['message_bytes']['command']} B, outcome "
                    f"{r['message_bytes']['outcome']} B; score {r['score']:.2f}",
                    flush=True,
                )
                if r["reference_s"] is not None:
                    print(f"    the mpc's cost reference (the RBC over the training months): {r['reference_s']:.1f} s")
                if r["es_generation_s"] is not None:
                    print(f"    one ES generation ({r['population']} perturbations as scenarios, 24 h): "
                          f"{r['es_generation_s']:.1f} s = {r['es_generation_s'] / r['population'] / 24:.4f} s per "
                          "perturbation-step", flush=True)  # fmt: skip
        filters = {(r["n"], r["backend"]): r for r in rows if r["aggregator"] == "filter"}
        for r in rows:
            base = filters.get((r["n"], r["backend"]))
            if r["aggregator"] == "mpc" and base is not None:
                ratio = r["per_step"]["wall"] / base["per_step"]["wall"]
                print(f"mpc against the filter, N = {r['n']}, {r['backend']}: {r['per_step']['wall']:.4f} s against "
                      f"{base['per_step']['wall']:.4f} s per step = {ratio:.1f}x")  # fmt: skip
        rows = [r for r in rows if r["aggregator"] == "filter"]
        local = {r["n"]: r for r in rows if r["backend"] == "local"}
        for r in rows:
            if r["backend"] == "ray" and r["n"] in local:
                extra = r["per_step"]["wall"] - local[r["n"]]["per_step"]["wall"]
                print(f"Ray overhead per step against local, N = {r['n']}: {extra:+.4f} s "
                      f"(Ray's messages and waiting alone: {r['per_step']['overhead']:.4f} s)")  # fmt: skip
        mem = sorted(local.values(), key=lambda r: r["n"])
        if len(mem) >= 2:
            a, b = mem[0], mem[-1]
            slope = (b["memory_total_bytes"] - a["memory_total_bytes"]) / (b["n"] - a["n"])
            print(f"memory, local: {slope / 1024:.1f} KiB per building between N = {a['n']} and {b['n']}")
        if args.year:
            cmd = [sys.executable, __file__, "--year-child", str(args.year), folders[args.year]]
            subprocess.run(cmd, check=True)
    if args.forecaster_cost:
        forecaster_cost()


if __name__ == "__main__":
    main()
