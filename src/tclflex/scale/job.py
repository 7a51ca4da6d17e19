"""``tclflex scale``: a synthetic district's closed loop on a backend, optional ES generations first, files out.

The pass is the one closed loop (``scheme.loop.run_closed_loop``) over the shards' building layer
(``scale.run.ShardedBuildings``), with the paper's filter (fixed theta, or learning online), the receding-horizon
LP over the buildings' batteries pooled by class (``mpc``: ``aggregator.mpc`` with ``groups``, the costs normalised
by the RBC on the odd months, its fallback the filter), or a user's aggregator. Writes into ``--out``:
``result.json`` (the score and the five metrics relative to the RBC, seconds per hourly step by part, message
sizes, peak memory, the final theta, the configuration), ``net.csv`` (hour, district net electricity, the RBC's)
and, with ES generations, ``es.csv`` (one row per generation: its hours, the population's mean and best score).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tclflex.aggregator import es
from tclflex.aggregator.base import Aggregator, AggregatorContext
from tclflex.aggregator.filter import FilterAggregator
from tclflex.aggregator.policy import ClassPolicyLayout
from tclflex.control.parameters import ModelParameters
from tclflex.core import cost
from tclflex.core.config import check_choice
from tclflex.core.errors import ConfigError
from tclflex.core.io import write_atomic
from tclflex.core.progress import progress_bar
from tclflex.core.types import IntArray
from tclflex.scale.backends import make_backend
from tclflex.scale.run import (
    AggregatorBuilder,
    es_generation,
    mpc_builder,
    online_filter,
    rbc_training_reference,
    run_district,
    training_day_starts,
)
from tclflex.scale.shard import ScaleConfig
from tclflex.scale.synth import SyntheticDistrict
from tclflex.scheme.parts import user_aggregator

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ScaleJob:
    """What ``tclflex scale`` runs.

    Attributes:
        backend, shards, threads_per_worker, ray_address: where the shards run (``make_backend``).
        hours: the online pass.
        es_generations: offline ES generations before the pass (0: the paper's initial policy), each on
            ``es_days`` days of an odd (training) month, ``es.population`` perturbations as scenarios.
        es_online: the paper's online ES during the pass (a perturbation a day, an update every
            ``es.population`` days).
        aggregator: ``filter`` (the paper's, with a per-class Phi), ``mpc`` (the receding-horizon LP over
            ``mpc_horizon_h`` hours) or a user's ``module:Class``.
        mpc_groups: how the ``mpc`` pools the buildings' batteries (by slot within each group): ``class-shift``
            (the buildings of one base building and one shift of its profiles: scaled copies of each other, their
            loads in step), ``class`` (of one base building) or ``building`` (none pooled: an LP of every tank).
        mpc_tank_hours: the hours of the window planned pool by pool; past them the pools of a slot are one.
        seed: the ES's randomness and the buildings' initial kappa (``ScaleConfig.parameter_spread``).
    """

    backend: str = "local"
    shards: int = 1
    threads_per_worker: int | None = 1
    ray_address: str | None = None
    hours: slice = field(default_factory=lambda: slice(0, 8759))
    es_generations: int = 0
    es_online: bool = False
    aggregator: str = "filter"
    mpc_horizon_h: int = 36
    mpc_groups: str = "class-shift"
    mpc_tank_hours: int = 12
    es_days: int = 1
    es: es.ESConfig = field(
        default_factory=lambda: es.ESConfig(learning_rate=0.001, sigma=0.001, population=8, antithetic=True)
    )
    seed: int = 0


MPC_GROUPS: tuple[str, ...] = ("class-shift", "class", "building")


def mpc_groups(district: SyntheticDistrict, name: str) -> IntArray:
    """(N,) each building's pool label for the ``mpc`` (``ScaleJob.mpc_groups``), in the district's order (the
    order of the shards' buildings)."""
    check_choice("mpc_groups", name, MPC_GROUPS)
    classes = np.asarray(district.base_index, dtype=np.int64)
    if name == "building":
        return np.arange(district.n_buildings, dtype=np.int64)
    if name == "class":
        return classes
    shift = np.asarray(district.shift_h, dtype=np.int64)
    return np.asarray(classes * (2 * int(np.abs(shift).max(initial=0)) + 1) + shift - shift.min(initial=0))


def run_job(district: SyntheticDistrict, config: ScaleConfig, job: ScaleJob, out: Path | None) -> dict[str, Any]:
    """Run the job (see the module docstring); returns what ``result.json`` holds."""
    n_classes = len(district.base.names)
    if job.aggregator not in ("filter", "mpc") and ":" not in job.aggregator:
        raise ConfigError(f"aggregator must be 'filter', 'mpc' or module:Class at scale, got {job.aggregator!r}")
    if job.aggregator == "mpc":
        check_choice("mpc_groups", job.mpc_groups, MPC_GROUPS)
        if job.es_online or not config.horizon_h <= job.mpc_tank_hours <= job.mpc_horizon_h:
            raise ConfigError(f"the mpc aggregator plans without the ES, pool by pool over horizon_h "
                              f"({config.horizon_h}) <= mpc_tank_hours <= mpc_horizon_h hours; got "
                              f"es_online={job.es_online}, mpc_tank_hours={job.mpc_tank_hours}, "
                              f"mpc_horizon_h={job.mpc_horizon_h}")  # fmt: skip
    c0 = time.perf_counter()
    backend = make_backend(
        job.backend, district, job.shards, config, threads_per_worker=job.threads_per_worker,
        ray_address=job.ray_address,
    )  # fmt: skip
    started_s = time.perf_counter() - c0
    log.info(
        f"{district.n_buildings} buildings in {job.shards} shard(s) on {job.backend} (started in {started_s:.1f} s)"
    )
    es_rows = []
    es_rng = np.random.default_rng(job.seed)
    kappa_rng = np.random.default_rng(np.random.SeedSequence([job.seed, 1]))
    try:
        classes = np.asarray(district.base_index, dtype=np.int64)
        state = es.init(ClassPolicyLayout(config.horizon_h, classes, district.share_weight, n_classes).initial_theta())
        if job.es_generations:
            starts = training_day_starts(district.base.month, job.es_days)
            with progress_bar(job.es_generations, "generation", "ES generations") as bar:
                for g in range(job.es_generations):
                    first = int(starts[(g * 7) % starts.size])
                    hours = slice(first, first + 24 * job.es_days)
                    gen = es_generation(backend, config, state, job.es, es_rng, hours, n_classes)
                    state = gen.state
                    scores = -100 * gen.returns
                    es_rows.append((g, hours.start, hours.stop, float(scores.mean()), float(scores.min())))
                    log.info(f"ES generation {g + 1}/{job.es_generations}: hours {hours.start}:{hours.stop}, "
                        f"population mean {scores.mean():.2f}, best {scores.min():.2f}")  # fmt: skip
                    bar.update(1)
        c1 = time.perf_counter()

        initial_kappa = None
        if config.parameter_spread > 0:
            truth = np.concatenate(backend.call("true_parameters", [()] * backend.n_shards))
            initial_kappa = ModelParameters.perturbed(truth, kappa_rng, config.parameter_spread).values
        builder: AggregatorBuilder | None = None
        if ":" in job.aggregator:
            spec = job.aggregator

            def builder(context: AggregatorContext, _layout: ClassPolicyLayout) -> Aggregator:
                return user_aggregator(spec, context)

        elif job.aggregator == "mpc":
            c2 = time.perf_counter()
            reference = rbc_training_reference(backend)
            log.info(f"the mpc's cost reference: the RBC over the training months ({time.perf_counter() - c2:.1f} s)")
            builder = mpc_builder(
                reference, job.mpc_horizon_h, mpc_groups(district, job.mpc_groups), state.theta, es_rng,
                config.apportion == "flexibility", tank_hours=job.mpc_tank_hours,
            )  # fmt: skip
        elif job.es_online:
            builder = online_filter(state.theta, job.es, es_rng, config.apportion == "flexibility")
        with progress_bar(job.hours.stop - job.hours.start, "h", "hours") as bar:
            shown = [0]

            def progress(done: int, total: int) -> None:
                bar.update(done - shown[0])
                shown[0] = done
                if done == total or done % (24 * 7) == 0:
                    rate = (time.perf_counter() - c1) / done
                    log.info(f"hour {done}/{total} ({rate:.3f} s per step)")

            run = run_district(
                backend, config, job.hours, n_classes, thetas=state.theta, aggregator=builder,
                initial_kappa=initial_kappa, progress=progress,
            )  # fmt: skip
    finally:
        backend.close()
    final = run.aggregator.theta if isinstance(run.aggregator, FilterAggregator) else state.theta
    result: dict[str, Any] = {
        "n_buildings": district.n_buildings,
        "seed": district.seed,
        "hours": [job.hours.start, job.hours.stop],
        "score": float(run.scores[0]),
        "metrics": {m: 100 * float(run.relative_costs[m][0]) for m in cost.SCORE_METRICS},
        "seconds_per_step": run.seconds_per_step,
        "backend_start_s": started_s,
        "message_bytes_per_shard": run.message_bytes,
        "peak_memory_bytes": run.peak_memory_bytes,
        "clipped_tank_hours": run.clipped_tank_hours,
        "qp_not_optimal": run.qp_not_optimal,
        "theta": [float(x) for x in final],
        "config": asdict(config),
        "job": {**{k: v for k, v in asdict(job).items() if k != "hours"}, "hours": [job.hours.start, job.hours.stop]},
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / "result.json", json.dumps(result, indent=2) + "\n")
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["hour", "district_net_kwh", "rbc_net_kwh"])
        for i, (e, r) in enumerate(zip(run.district_net_kwh[0], run.rbc_net_kwh, strict=True)):
            w.writerow([job.hours.start + i, repr(float(e)), repr(float(r))])
        write_atomic(out / "net.csv", buf.getvalue())
        if es_rows:
            buf = io.StringIO()
            w = csv.writer(buf, lineterminator="\n")
            w.writerow(["generation", "start_hour", "stop_hour", "population_mean_score", "population_best_score"])
            w.writerows(es_rows)
            write_atomic(out / "es.csv", buf.getvalue())
    return result
