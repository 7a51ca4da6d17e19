"""Runs of the scheme over zones, protocols and seeds, with results written as they finish.

Output folder layout (all plain text):

    OUT/config.json                              the resolved configuration and the run's options
    OUT/zone{Z}_{protocol}/seed{S}/result.json   the evaluation (``tclflex evaluate --json`` keys + seed) and
                                                 the final policy, clipping and the time split
    OUT/zone{Z}_{protocol}/seed{S}/learning_curve.csv     day, day_relative_cost (the day's five metrics vs the
                                                 RBC's on that day, x 100: minus the ES return), score_so_far
                                                 (the pass's score over the hours up to that day's end)
    OUT/zone{Z}_{protocol}/seed{S}/parameter_error.csv    day, each parameter's mean relative error
    OUT/zone{Z}_{protocol}/seed0/actions.csv    seed 0 only: the applied actions (``tclflex evaluate --actions``)
    OUT/zone{Z}_{protocol}/seed0/trace.parquet  seed 0 only: the actions replayed through the simulator, hour by
                                                 hour, in the layout of ``tclflex evaluate --trace-out``
                                                 (``files.read_trace`` reads it; ``--trace-format csv``: trace.csv)
    OUT/summary.json, OUT/summary.csv            mean and std over seeds of the score and each objective,
                                                 with the no-storage row beside
    OUT/table.txt                                the printed table

    OUT/zone{Z}_{protocol}/seed{S}/complete.json written last: the pass's identity (version, method,
                                                 configuration, data fingerprint, protocol, hours, seed,
                                                 forecaster weights) and every file's checksum

A pass counts as done only when its ``complete.json`` matches the run's identity and every file it lists is
intact, so an interrupted run leaves every finished pass on disk and ``--resume`` finishes the rest, and never
takes a pass of another run (other hours, data, seed, configuration) for one of this run.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import hashlib
import json
import logging
import multiprocessing
import os
import queue as queue_module
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tclflex.app.files import write_actions_csv, write_trace
from tclflex.app.provenance import provenance
from tclflex.control.parameters import PARAMETER_NAMES
from tclflex.core import cost
from tclflex.core.errors import ConfigError
from tclflex.core.io import check_output_dir, write_atomic
from tclflex.core.processes import die_with_parent, terminate
from tclflex.core.progress import progress_bar
from tclflex.data import DistrictData, data_fingerprint, load_folder, load_zone
from tclflex.data.protocol import protocol_hours
from tclflex.forecast.base import no_storage_net_kwh
from tclflex.scheme import SchemeRun, run_scheme, training_net_demand
from tclflex.scheme.config import config_from_dict
from tclflex.sim.evaluate import evaluate_actions, policy_actions, protocol_period

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Job:
    """One pass of a method (the scheme, ``td3`` or ``ppo``) on a district (bundled zone or folder), a protocol
    and a seed."""

    zone: str  # "1".."4", or the folder's path for --data
    protocol: str
    seed: int
    hours: str | None  # START:END of the protocol's data, or None for the default period
    method: str = "scheme"
    trace_format: str = "parquet"  # seed 0's trace: trace.parquet or trace.csv

    @property
    def key(self) -> str:
        return f"zone{zone_label(self.zone)}_{self.protocol}/seed{self.seed}"


def zone_label(zone: str) -> str:
    """How a district is named in folders and tables: a bundled zone by its number, a folder by its name."""
    return zone if zone.isdigit() else Path(zone).name


@functools.lru_cache(maxsize=8)
def district_data(zone: str) -> DistrictData:
    """The data of a job's district: a bundled zone ("1".."4") or a folder's path."""
    return load_zone(int(zone)) if zone.isdigit() else load_folder(zone)


def write_replay(
    folder: Path, district: Any, hours: slice, actions: Any, score: float, trace_format: str = "parquet"
) -> None:
    """Replay a pass's actions through the simulator and write ``actions.csv`` and the trace; the replay must
    score what the pass scored (else RuntimeError: the pass and the simulator disagree)."""
    if not district.has_tank.any():
        log.info(f"{folder}: the district has no tank: no actions.csv or trace to write")
        return
    evaluation, trajectory = evaluate_actions(district, actions, hours, protocol="replay", record=True)
    if abs(evaluation.score - score) > 1e-9 * max(1.0, abs(score)):
        raise RuntimeError(f"replayed actions score {evaluation.score!r}, the pass scored {score!r}")
    write_actions_csv(folder / "actions.csv", district, actions)
    write_trace(folder / f"trace.{trace_format}", district, trajectory)


def run_job(
    job: Job, config: Any, out: Path | None, progress: Callable[[int, int, float], None] | None
) -> dict[str, Any]:
    """Run one pass and write its folder; returns the result object of ``result.json``."""
    data = district_data(job.zone)
    district, hours = protocol_period(data, job.protocol, job.hours)
    if job.method != "scheme":
        return _run_rl_job(job, config, district, hours, out, progress)
    training = training_net_demand(no_storage_net_kwh(data), data.month)
    t0 = time.perf_counter()
    run: SchemeRun = run_scheme(
        district, hours, config, job.seed, training, protocol=job.protocol, progress=progress, training_data=data
    )
    seconds = time.perf_counter() - t0
    result = run.evaluation.to_json() | {
        "seed": job.seed,
        "seconds": seconds,
        "clipped_energy_share": run.clipped_energy_share,
        "clipped_tank_hours": run.clipped_tank_hours,
        "time_split_s": run.time_split,
        "policy": {"omega": run.omega.tolist(), "phi": run.phi.tolist()},
    }
    if config.aggregator == "mpc":
        result["mpc_lp"] = {"failed_hours": run.lp_failures, "simplex_iterations": run.lp_simplex_iterations}
    if out is not None:
        folder = out / job.key
        folder.mkdir(parents=True, exist_ok=True)
        daily = run.daily_relative_cost
        with (folder / "learning_curve.csv").open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["day", "day_relative_cost", "score_so_far"])
            for d, value in enumerate(daily):
                writer.writerow([d, f"{100 * value:.6g}", f"{run.score_so_far[d]:.6g}"])
        with (folder / "parameter_error.csv").open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["day", *PARAMETER_NAMES])
            for d, row in enumerate(run.parameter_error):
                writer.writerow([d, *(f"{v:.6g}" for v in row)])
        if job.seed == 0:
            write_replay(folder, district, hours, run.actions, run.evaluation.score, job.trace_format)
        result["made"] = provenance()
        write_atomic(folder / "result.json", json.dumps(result, indent=2))
        write_complete(folder, pass_identity(job, config))
    return result


def _run_rl_job(
    job: Job,
    config: Any,
    district: Any,
    hours: slice,
    out: Path | None,
    progress: Callable[[int, int, float], None] | None,
) -> dict[str, Any]:
    from tclflex.baselines.rl import RUNNERS

    def steps(done: int, total: int) -> None:
        if progress is not None:
            progress(done, total, float("nan"))

    run = RUNNERS[job.method](district, hours, config, job.seed, steps)
    result = run.evaluation.to_json() | {
        "protocol": job.protocol,
        "seed": job.seed,
        "seconds": run.seconds,
        "pass_scores": run.pass_scores,
        "method": job.method,
    }
    if out is not None:
        folder = out / job.key
        folder.mkdir(parents=True, exist_ok=True)
        if job.seed == 0:
            write_replay(folder, district, hours, run.actions, run.evaluation.score, job.trace_format)
        result["made"] = provenance()
        write_atomic(folder / "result.json", json.dumps(result, indent=2))
        write_complete(folder, pass_identity(job, config))
    return result


def _config_from_dict(method: str, values: dict[str, Any]) -> Any:
    if method == "scheme":
        return config_from_dict(values)
    from tclflex.baselines.rl import rl_config_from_dict

    return rl_config_from_dict(values)


def jobs_for(
    zones: Sequence[str],
    protocols: Sequence[str],
    seeds: int,
    hours: str | None,
    method: str = "scheme",
    trace_format: str = "parquet",
) -> list[Job]:
    return [Job(z, p, s, hours, method, trace_format) for z in zones for p in protocols for s in range(seeds)]


def _options(jobs: Sequence[Job]) -> dict[str, Any]:
    return {
        "zones": sorted({j.zone for j in jobs}),
        "protocols": sorted({j.protocol for j in jobs}),
        "seeds": max(j.seed for j in jobs) + 1,
        "hours": jobs[0].hours,
    }


def plain_config(config: Any) -> Any:
    """A configuration as it reads back from ``config.json`` (tuples become lists), for comparing with one."""
    return json.loads(json.dumps(config.to_dict()))


COMPLETE_FILE = "complete.json"


def _sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@functools.lru_cache(maxsize=8)
def _data_fingerprint(zone: str) -> str:
    return data_fingerprint(district_data(zone))


@functools.lru_cache(maxsize=4)
def _weights_fingerprint(config: Any) -> str | None:
    """The forecaster weights a learned forecaster reads (every file of the weights folder: the shipped one, or
    the configuration's ``forecast_weights``), or None."""
    forecaster = str(getattr(config, "forecaster", ""))
    if "seq2seq" not in forecaster and "gbm" not in forecaster:
        return None
    from tclflex.forecast.weights import shipped_weights_dir

    own = str(getattr(config, "forecast_weights", ""))
    root = (Path(own) if own else shipped_weights_dir()).resolve()
    if not root.is_dir():
        raise ConfigError(f"forecast_weights {own}: not a folder (make one with tclflex forecast train --out)")
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.is_file():
            digest.update(str(path.relative_to(root)).encode() + b"\0" + _sha256_file(path).encode())
    return digest.hexdigest()[:24]


def pass_identity(job: Job, config: Any) -> dict[str, Any]:
    """Everything that determines a pass's result: the package's version, the method and its configuration, the
    data's content, the protocol and the hours it resolves to, the seed, and the forecaster weights it reads."""
    from tclflex import __version__

    period = protocol_hours(district_data(job.zone), job.protocol, job.hours)
    return {
        "tclflex": __version__,
        "method": job.method,
        "config": plain_config(config),
        "district": job.key.split("/")[0],
        "data": _data_fingerprint(job.zone),
        "protocol": job.protocol,
        "hours": [period.start, period.stop],
        "seed": job.seed,
        "weights": _weights_fingerprint(config),
    }


def fingerprint(identity: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:24]


def write_complete(folder: Path, identity: dict[str, Any]) -> None:
    """The pass's completion record, written last (atomically): its identity and every file's checksum."""
    files = {p.name: _sha256_file(p) for p in sorted(folder.iterdir()) if p.is_file() and p.name != COMPLETE_FILE}
    record = {"fingerprint": fingerprint(identity), "identity": identity, "files": files}
    write_atomic(folder / COMPLETE_FILE, json.dumps(record, indent=2, sort_keys=True) + "\n")


def _differences(stored: Any, identity: dict[str, Any]) -> list[str]:
    if not isinstance(stored, dict):
        return ["the completion record"]
    out = []
    for key, value in identity.items():
        if stored.get(key) != value:
            if key == "config" and isinstance(stored.get(key), dict):
                keys = sorted(k for k in set(value) | set(stored[key]) if value.get(k) != stored[key].get(k))
                out.append("config (" + ", ".join(keys) + ")")
            elif key == "hours":
                have = stored.get(key)
                have_text = f"{have[0]}:{have[1]}" if isinstance(have, list) and len(have) == 2 else repr(have)
                out.append(f"hours ({have_text} on disk, {value[0]}:{value[1]} now)")
            elif key in ("data", "weights"):
                out.append(f"{key} (other content)")
            else:
                out.append(f"{key} ({stored.get(key)!r} on disk, {value!r} now)")
    return out


def pass_status(folder: Path, identity: dict[str, Any]) -> tuple[str, list[str]]:
    """``done`` (complete, same identity, every file intact), ``empty`` (nothing there), ``incomplete`` (files
    but no valid completion record, or a file changed since) or ``other`` (a complete pass of another run; with
    what differs)."""
    record_path = folder / COMPLETE_FILE
    if not folder.is_dir() or not any(folder.iterdir()):
        return "empty", []
    try:
        record = json.loads(record_path.read_text())
        files = record["files"]
        stored_fp = record["fingerprint"]
    except (OSError, ValueError, KeyError, TypeError):
        return "incomplete", []
    if stored_fp != fingerprint(identity):
        return "other", _differences(record.get("identity"), identity)
    for name, checksum in files.items():
        path = folder / name
        if not path.is_file() or _sha256_file(path) != checksum:
            return "incomplete", [name]
    return "done", []


def stored_config_matches(stored: Any, config: Any) -> bool:
    """Whether a configuration read back from ``config.json`` is ``config``, keys added since it was written
    taking their defaults (so a folder from an older tclflex resumes when nothing it ran has changed)."""
    from tclflex.scheme.config import RunConfig

    if not isinstance(stored, dict):
        return False
    try:
        rebuilt = _config_from_dict("scheme" if isinstance(config, RunConfig) else "rl", stored)
    except (ConfigError, TypeError, ValueError):
        return False
    return bool(plain_config(rebuilt) == plain_config(config))


def prepare_out(out: Path, config: Any, jobs: Sequence[Job], resume: bool, *, rerun_stale: bool = False) -> list[Job]:
    """Check the output folder before any work; the jobs still to run.

    A pass counts as done only when its completion record matches this run's identity (``pass_identity``) and
    every file it lists is intact. Without ``resume`` a folder that already holds passes is refused; with it,
    the done passes are kept, incomplete ones are rerun, and passes of another run (other hours, data, seed,
    configuration, weights or version) are refused with what differs, or, with ``rerun_stale``, moved aside to
    ``<pass>.stale`` and rerun.
    """
    check_output_dir(out)
    status = {j: pass_status(out / j.key, pass_identity(j, config)) for j in jobs}
    present = [j for j, (state, _) in status.items() if state != "empty"]
    if present and not resume:
        raise ConfigError(f"{out} already holds results: use --resume to finish them, or another --out")
    other = [(j, why) for j, (state, why) in status.items() if state == "other"]
    if other and not rerun_stale:
        job, why = other[0]
        more = f" (and {len(other) - 1} more passes)" if len(other) > 1 else ""
        raise ConfigError(f"{out / job.key} holds a pass of another run{more}: {'; '.join(why)} differ; use another "
                          "--out, or --rerun-stale to move such passes aside and run them again")  # fmt: skip
    todo = []
    for job in jobs:
        state, why = status[job]
        folder = out / job.key
        if state == "done":
            continue
        if state == "other" or state == "incomplete":
            stale = folder.with_name(folder.name + ".stale")
            if stale.exists():
                shutil.rmtree(stale)
            folder.rename(stale)
            reason = "of another run" if state == "other" else "incomplete" + (f" ({why[0]} changed)" if why else "")
            log.info(f"{folder}: {reason}; moved to {stale}, the pass is rerun")
        todo.append(job)
    meta = {"config": plain_config(config), "options": _options(jobs)}
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "config.json", json.dumps(meta, indent=2, sort_keys=True))
    return todo


class _DayProgress:
    """A pass's progress (days done, score so far) as log lines, at most one every ``every_s`` seconds a pass."""

    def __init__(self, every_s: float = 2.0) -> None:
        self.every_s = every_s
        self._last: dict[str, float] = {}

    def __call__(self, key: str, day: int, days: int, score: float) -> None:
        now = time.perf_counter()
        if now - self._last.get(key, -np.inf) > self.every_s or day == days:
            self._last[key] = now
            if np.isnan(score):
                log.info(f"  {key}: step {day}/{days}")
            else:
                log.info(f"  {key}: day {day}/{days}, score so far {score:.2f}")


_WORKER_PROGRESS: Any = None  # a worker process's queue to the parent (``run_all``)


def _init_worker(queue: Any) -> None:
    global _WORKER_PROGRESS
    die_with_parent()
    _WORKER_PROGRESS = queue
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _run_job_in_worker(job: Job, config_dict: dict[str, Any], out: str | None) -> dict[str, Any]:
    """One pass in a worker process; its days go up the queue ``_init_worker`` was given (the parent thins them)."""

    def progress(day: int, days: int, score: float) -> None:
        if _WORKER_PROGRESS is not None:
            _WORKER_PROGRESS.put((job.key, day, days, score))

    return run_job(job, _config_from_dict(job.method, config_dict), Path(out) if out else None, progress)


def run_all(
    jobs: Sequence[Job], config: Any, out: Path | None, *, n_workers: int = 1
) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run the jobs (in worker processes when n_workers > 1), yielding each result as it finishes. Progress (each
    pass's days, from the workers too, and the passes done) is logged (``tclflex.app.experiment``), with a bar
    over the passes on a terminal."""
    days = _DayProgress()
    with progress_bar(len(jobs), "pass", "passes") as bar:

        def finished(k: int, job: Job, result: dict[str, Any]) -> None:
            log.info(f"[{k + 1}/{len(jobs)}] {job.key}: score {result['score']:.2f} ({result['seconds']:.1f} s)")
            bar.update(1)

        if n_workers <= 1 or len(jobs) <= 1:
            for k, job in enumerate(jobs):
                result = run_job(job, config, out, functools.partial(days, job.key))
                finished(k, job, result)
                yield job, result
            return
        context = multiprocessing.get_context()
        queue = context.Queue()
        with ProcessPoolExecutor(max_workers=n_workers, mp_context=context, initializer=_init_worker,
                                 initargs=(queue,)) as pool:  # fmt: skip
            futures = {
                pool.submit(_run_job_in_worker, job, config.to_dict(), str(out) if out else None): job for job in jobs
            }
            pending = set(futures)
            k = 0
            try:
                while pending:
                    done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                    while not queue.empty():
                        days(*queue.get_nowait())
                    for future in done:
                        job = futures[future]
                        result = future.result()
                        finished(k, job, result)
                        k += 1
                        yield job, result
                with contextlib.suppress(queue_module.Empty):  # the last messages, still on their way up
                    while True:
                        days(*queue.get(timeout=0.2))
            except BaseException:  # an error, or SIGTERM / Ctrl-C: no worker goes on without the parent
                for f in futures:
                    f.cancel()
                stop_pool(pool)
                raise


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a process pool's workers now (the passes they were running are lost; the finished ones are on disk)."""
    workers = list((getattr(pool, "_processes", None) or {}).values())  # the executor's own worker table
    pool.shutdown(wait=False, cancel_futures=True)
    terminate(workers)


def baseline_row(zone: str, protocol: str, hours: str | None, policy: str) -> dict[str, Any]:
    """The evaluation of a baseline policy (``none`` or ``rbc``) on a zone or folder, protocol and period."""
    district, period = protocol_period(district_data(zone), protocol, hours)
    evaluation, _ = evaluate_actions(district, policy_actions(district, policy, period), period, protocol=protocol)
    return evaluation.to_json()


def no_storage_row(zone: str, protocol: str, hours: str | None) -> dict[str, Any]:
    return baseline_row(zone, protocol, hours, "none")


def seed_statistics(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std over the passes (seeds) of one zone and protocol: the score and each objective."""
    scores = np.array([r["score"] for r in results])
    metrics = {m: np.array([r["metrics"][m] for r in results]) for m in cost.SCORE_METRICS}
    return {
        "seeds": len(results),
        "score_mean": float(scores.mean()),
        "score_std": float(scores.std()),
        "metrics_mean": {m: float(v.mean()) for m, v in metrics.items()},
        "metrics_std": {m: float(v.std()) for m, v in metrics.items()},
    }


def summarise(results: Sequence[tuple[Job, dict[str, Any]]]) -> list[dict[str, Any]]:
    """Mean and std over seeds of the score and each objective, per zone and protocol."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    hours: dict[tuple[str, str], str | None] = {}
    for job, result in results:
        groups.setdefault((job.zone, job.protocol), []).append(result)
        hours[(job.zone, job.protocol)] = job.hours
    rows = []
    for (zone, protocol), items in groups.items():
        rows.append(
            {
                "method": items[0].get("method", "scheme"),
                "zone": items[0]["zone"],
                "protocol": protocol,
                "hours": items[0]["hours"],
                **seed_statistics(items),
                "no_storage": no_storage_row(zone, protocol, hours[(zone, protocol)]),
            }
        )
    return rows


def format_summary(rows: Sequence[dict[str, Any]], label: str) -> str:
    short = {"ramping": "ramping", "1-load_factor": "1-load_f", "average_daily_peak": "daily_pk",
             "peak_demand": "peak", "net_electricity_consumption": "net_cons"}  # fmt: skip
    head = f"{'zone':<8} {'protocol':<11} {'method':<22} {'score':>14}" + "".join(
        f" {short[m]:>9}" for m in cost.SCORE_METRICS
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        ns = r["no_storage"]
        lines.append(
            f"{r['zone']!s:<8} {r['protocol']:<11} {'No storage':<22} {ns['score']:>14.2f}"
            + "".join(f" {ns['metrics'][m]:>9.2f}" for m in cost.SCORE_METRICS)
        )
        lines.append(
            f"{r['zone']!s:<8} {r['protocol']:<11} {'RBC':<22} {100.0:>14.2f}"
            + "".join(f" {100.0:>9.2f}" for _ in cost.SCORE_METRICS)
        )
        score = f"{r['score_mean']:.2f} +- {r['score_std']:.2f}"
        lines.append(
            f"{r['zone']!s:<8} {r['protocol']:<11} {label:<22} {score:>14}"
            + "".join(f" {r['metrics_mean'][m]:>9.2f}" for m in cost.SCORE_METRICS)
        )
    lines.append(f"(relative to the RBC over the same hours, x 100; mean +- std over {rows[0]['seeds']} seed(s))")
    return "\n".join(lines)


def write_summary(out: Path, rows: Sequence[dict[str, Any]], table: str) -> None:
    write_atomic(out / "summary.json", json.dumps(list(rows), indent=2))
    with (out / "summary.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["zone", "protocol", "method", "seeds", "score_mean", "score_std",
                         *(f"{m}_mean" for m in cost.SCORE_METRICS)])  # fmt: skip
        for r in rows:
            ns = r["no_storage"]
            writer.writerow([r["zone"], r["protocol"], "no_storage", 1, ns["score"], 0.0,
                             *(ns["metrics"][m] for m in cost.SCORE_METRICS)])  # fmt: skip
            writer.writerow([r["zone"], r["protocol"], r["method"], r["seeds"], r["score_mean"], r["score_std"],
                             *(r["metrics_mean"][m] for m in cost.SCORE_METRICS)])  # fmt: skip
    write_atomic(out / "table.txt", table + "\n")


def load_results(out: Path, jobs: Sequence[Job], config: Any) -> list[tuple[Job, dict[str, Any]]]:
    """The results on disk of these jobs' complete passes of this run (``pass_status`` done)."""
    found = []
    for job in jobs:
        folder = out / job.key
        if pass_status(folder, pass_identity(job, config))[0] == "done":
            found.append((job, json.loads((folder / "result.json").read_text())))
    return found
