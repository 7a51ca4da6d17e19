"""``tclflex reproduce``: every method of the paper's Table III on the four zones, both protocols and five seeds,
then a report (``tclflex.app.report``) with Tables II and III beside the paper's, Figure 4 and the plots a reader wants.

Output folder layout:

    OUT/runs/{method}/...           each learning method's passes, in the layout of ``tclflex run --out``
                                    (``tclflex.app.experiment``): finished passes are reused on a rerun; a folder
                                    made with another configuration or period is moved to ``{method}.stale``
    OUT/results.json                every number of the report (Table II, Table III per seed and summarised)
    OUT/passes.csv                  one row per pass: method, zone, protocol, seed, score, the five metrics
    OUT/table_iii.csv, table_ii.csv the report's tables
    OUT/report.md, OUT/report.html  the report (the HTML page has the figures inline)
    OUT/figures/*.png               the figures

``--quick`` is a smoke run of the whole pipeline: zone 1, one seed, two summer weeks of the full year: no storage,
RBC, ours with oracle and learned forecasts (the paper's, and with the flexibility apportioning), PPO (a few
hundred steps) and the perfect-foresight LP; TD3 is left out; Table II is scored on every
``QUICK_TABLE_II_STRIDE_H``-th hour of the held-out months.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tclflex.app import experiment
from tclflex.app.provenance import describe_commits, machine, provenance, source_commit
from tclflex.core import cost
from tclflex.core.errors import ConfigError
from tclflex.core.io import write_atomic
from tclflex.core.processes import die_with_parent
from tclflex.core.progress import progress_bar
from tclflex.data import ZONES
from tclflex.data.protocol import PROTOCOLS
from tclflex.scheme.config import load_config
from tclflex.sim.evaluate import protocol_period

log = logging.getLogger(__name__)


#: The paper's Table III (test split, one pass; mean and std over 5 seeds where it gives them).
PAPER_TABLE_III: dict[str, list[tuple[float, float | None]]] = {
    "no_storage": [(100.0, None), (104.4, None), (105.4, None), (104.3, None)],
    "rbc": [(100.0, None)] * 4,
    "td3": [(104.4, 0.45), (107.5, 0.62), (110.1, 0.57), (108.1, 0.27)],
    "ppo": [(100.7, 0.34), (106.5, 0.69), (105.3, 0.71), (103.8, 0.38)],
    "ours_seq2seq": [(80.3, 0.86), (83.3, 3.1), (84.5, 3.1), (84.8, 2.7)],
}
#: The 2020 CityLearn challenge winner (PikaPika), full year, as published for the 2020 challenge.
CHALLENGE_WINNER_FULL_YEAR = [77.2, 80.8, 80.6, 80.4]
#: The paper's Figure 4 text: its controller's objectives relative to the RBC (x 100), mean over the zones.
PAPER_FIGURE_4_MEAN = {
    "ramping": 56.4,
    "1-load_factor": 85.4,
    "average_daily_peak": 80.7,
    "peak_demand": 92.3,
    "net_electricity_consumption": 101.25,
}
QUICK_HOURS = "4344:4680"  # two weeks from 1 July, full year


@dataclass(frozen=True)
class Method:
    """A row of Table III: ``kind`` is ``scheme``, ``td3`` or ``ppo`` (learning, run through
    ``tclflex.app.experiment``), ``none`` / ``rbc`` (deterministic baselines, simulated directly) or ``oracle`` (the
    perfect-foresight LP, ``tclflex.aggregator.oracle``, one solve per zone and protocol, kept on disk)."""

    name: str
    label: str
    kind: str
    config: Any = None


@dataclass(frozen=True)
class Plan:
    """What a reproduce run covers."""

    zones: tuple[str, ...]
    protocols: tuple[str, ...]
    seeds: int
    hours: str | None
    methods: tuple[Method, ...]
    quick: bool
    weights: str = ""  # the learned forecasters' weights folder; empty: the shipped ones


def default_methods(quick: bool, weights: str = "") -> tuple[Method, ...]:
    from tclflex.baselines.rl import PPOConfig, RLConfig

    rl = RLConfig(ppo=PPOConfig(n_steps=96, batch_size=32, n_epochs=2)) if quick else RLConfig()
    paper, flexibility = load_config("paper"), load_config("flexibility")
    flex_no_es, mpc_weekly = load_config("flexibility_no_es"), load_config("mpc_weekly")
    mpc_district = load_config("mpc_district")  # the best online one
    methods = [
        Method("perfect_foresight", "Perfect foresight (LP bound)", "oracle"),
        Method("no_storage", "No storage", "none"),
        Method("rbc", "RBC", "rbc"),
        Method("ours_oracle", "Ours (oracle forecasts)", "scheme", paper.replace(forecaster="oracle")),
        Method("ours_seq2seq", "Ours (learned forecasts)", "scheme", paper.replace(forecaster="seq2seq")),
        Method(
            "ours_flex_oracle",
            "Ours + flexibility apportioning (oracle forecasts)",
            "scheme",
            flexibility.replace(forecaster="oracle"),
        ),
        Method(
            "ours_flex_seq2seq",
            "Ours + flexibility apportioning (learned forecasts)",
            "scheme",
            flexibility.replace(forecaster="seq2seq"),
        ),
        Method(
            "flex_no_es_oracle",
            "Ours + flexibility apportioning, ES off (oracle forecasts)",
            "scheme",
            flex_no_es.replace(forecaster="oracle"),
        ),
        Method(
            "flex_no_es_seq2seq",
            "Ours + flexibility apportioning, ES off (learned forecasts)",
            "scheme",
            flex_no_es.replace(forecaster="seq2seq"),
        ),
        Method(
            "flex_no_es_seq2seq_yday",
            "Ours + flexibility apportioning, ES off (learned forecasts, yesterday beyond 12 h)",
            "scheme",
            flex_no_es.replace(forecaster="seq2seq+yesterday"),
        ),
        Method(
            "mpc_oracle",
            "Receding-horizon LP aggregator, 36 h (oracle forecasts)",
            "scheme",
            mpc_district.replace(forecaster="oracle"),
        ),
        Method(
            "mpc_seq2seq_weekly",
            "Receding-horizon LP aggregator, 36 h (learned forecasts, weekly beyond 12 h)",
            "scheme",
            mpc_weekly,
        ),
        Method(
            "mpc_seq2seq_district",
            "Receding-horizon LP aggregator, 36 h (learned forecasts, district-corrected and averaged with their "
            "schedule forecast with boosted cooling, weekly beyond 12 h)",
            "scheme",
            mpc_district,
        ),
        Method("ppo", "PPO", "ppo", rl),
    ]
    if not quick:
        methods.insert(len(methods) - 1, Method("td3", "TD3", "td3", rl))  # before PPO
    if weights:  # the learned forecasters read these weights
        methods = [
            replace(m, config=m.config.replace(forecast_weights=weights))
            if m.kind == "scheme" and m.config.forecaster.startswith("seq2seq")
            else m
            for m in methods
        ]
    return tuple(methods)


def make_plan(quick: bool, data: str | None = None, weights: str = "") -> Plan:
    """The four zones (``--quick``: zone 1's two summer weeks), or a district folder: its first two weeks with
    ``--quick``, else both protocols (the full year only when it has no even months); ``weights``: the learned
    forecasters' (a ``tclflex forecast train`` folder) instead of the shipped ones."""
    if data is not None:
        folder = str(Path(data).resolve())
        district = experiment.district_data(folder)
        if quick:
            hours = f"0:{min(district.n_hours, 336)}"
            return Plan((folder,), ("full-year",), 1, hours, default_methods(True, weights), True, weights)
        even = int((district.month % 2 == 0).sum()) >= 2
        protocols = PROTOCOLS if even else ("full-year",)
        return Plan((folder,), protocols, 5, None, default_methods(False, weights), False, weights)
    if quick:
        return Plan(("1",), ("full-year",), 1, QUICK_HOURS, default_methods(True, weights), True, weights)
    return Plan(tuple(map(str, ZONES)), PROTOCOLS, 5, None, default_methods(False, weights), False, weights)


def _check_installed() -> None:
    missing = []
    for module, extra in (
        ("matplotlib", "report"),
        ("torch", "forecast"),
        ("lightgbm", "forecast"),
        ("stable_baselines3", "rl"),
    ):
        try:
            __import__(module)
        except ImportError:
            missing.append(f"{module} (pip install 'tclflex[{extra}]')")
    if missing:
        raise ConfigError("tclflex reproduce needs " + ", ".join(missing))


def _prepare_method_folder(folder: Path, config: Any, hours: str | None, *, move: bool = True) -> bool:
    """Whether a method's folder holds passes of this configuration and period (or nothing yet); one made
    otherwise is moved aside (``move``) or left alone and reported."""
    meta = folder / "config.json"
    if not meta.is_file():
        return True
    stored = json.loads(meta.read_text())
    if (
        experiment.stored_config_matches(stored.get("config"), config)
        and stored.get("options", {}).get("hours") == hours
    ):
        return True
    if not move:
        log.info(f"{folder}: made with another configuration or period; left out of the report")
        return False
    stale = folder.with_name(folder.name + ".stale")
    if stale.exists():
        shutil.rmtree(stale)
    folder.rename(stale)
    log.info(f"{folder}: made with another configuration or period; moved to {stale}, its passes are rerun")
    return True


def _run_learning(
    method: Method, plan: Plan, out: Path, workers: int, report_only: bool = False
) -> list[tuple[Any, dict[str, Any]]]:
    folder = out / "runs" / method.name
    if not _prepare_method_folder(folder, method.config, plan.hours, move=not report_only):
        return []
    jobs = experiment.jobs_for(plan.zones, plan.protocols, plan.seeds, plan.hours, method.kind)
    if report_only:
        found = experiment.load_results(folder, jobs, method.config)
        log.info(f"{method.label}: {len(found)} of {len(jobs)} passes on disk")
        return found
    todo = experiment.prepare_out(folder, method.config, jobs, resume=True, rerun_stale=True)
    log.info(f"{method.label}: {len(jobs) - len(todo)} of {len(jobs)} passes already done")
    if todo:
        if method.kind == "scheme" and method.config.forecaster.startswith("seq2seq"):
            _warm_forecast_cache(plan.zones)
        n = max(1, min(workers, len(todo)))
        for _ in experiment.run_all(todo, method.config, folder, n_workers=n):
            pass
    return experiment.load_results(folder, jobs, method.config)


def _warm_forecast_cache(zones: Sequence[str]) -> None:
    """Compute the learned forecasts of each zone once, here, before worker processes read them from the cache."""
    from tclflex.forecast.learned import predict_all_hours

    for zone in zones:
        t0 = time.perf_counter()
        predict_all_hours(experiment.district_data(zone))
        log.info(f"learned forecasts of zone {zone} ready ({time.perf_counter() - t0:.1f} s)")


def _deterministic(method: Method, plan: Plan) -> list[dict[str, Any]]:
    return [
        experiment.baseline_row(zone, protocol, plan.hours, method.kind)
        | {"seed": 0, "seconds": 0.0, "made": provenance()}
        for zone in plan.zones
        for protocol in plan.protocols
    ]


def _oracle_job(zone: str, protocol: str, hours_option: str | None, folder: str) -> dict[str, Any]:
    from tclflex.baselines.oracle import perfect_foresight

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    district, hours = protocol_period(experiment.district_data(zone), protocol, hours_option)
    plan = perfect_foresight(district, hours, protocol=protocol)
    path = Path(folder)
    path.mkdir(parents=True, exist_ok=True)
    experiment.write_replay(path, district, hours, plan.actions, plan.evaluation.score)
    result = plan.to_json() | {"seed": 0, "hours_option": hours_option, "made": provenance()}
    write_atomic(path / "result.json", json.dumps(result, indent=2))
    return result


def _oracle(method: Method, plan: Plan, out: Path, workers: int, report_only: bool = False) -> list[dict[str, Any]]:
    """The perfect-foresight plan of every zone and protocol: solved once, then read from OUT/runs."""
    from concurrent.futures import ProcessPoolExecutor

    cases = [
        (z, p, str(out / "runs" / method.name / f"zone{experiment.zone_label(z)}_{p}" / "seed0"))
        for z in plan.zones
        for p in plan.protocols
    ]
    found: dict[str, dict[str, Any]] = {}
    for _, _, folder in cases:
        path = Path(folder) / "result.json"
        if path.is_file():
            stored = json.loads(path.read_text())
            if stored.get("hours_option") == plan.hours:
                found[folder] = stored
    todo = [] if report_only else [c for c in cases if c[2] not in found]
    log.info(f"{method.label}: {len(found)} of {len(cases)} LPs already solved")
    if todo:
        with (
            ProcessPoolExecutor(max_workers=max(1, min(workers, len(todo))), initializer=die_with_parent) as pool,
            progress_bar(len(todo), "LP", "perfect-foresight LPs") as bar,
        ):
            futures = {pool.submit(_oracle_job, z, p, plan.hours, folder): (z, p, folder) for z, p, folder in todo}
            try:
                for future, (z, p, folder) in futures.items():
                    found[folder] = future.result()
                    bar.update(1)
                    log.info(f"  perfect foresight, zone {z}, {p}: {found[folder]['score']:.2f} "
                        f"({found[folder]['seconds']:.0f} s)")  # fmt: skip
            except BaseException:  # an error, or SIGTERM / Ctrl-C: no LP goes on without the parent
                experiment.stop_pool(pool)
                raise
    return [found[folder] | {"protocol": p} for _, p, folder in cases if folder in found]


def summarise(method: Method, passes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Table III rows of one method: mean and std over seeds per zone and protocol."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for p in passes:
        groups.setdefault((str(p["zone"]), p["protocol"]), []).append(p)
    return [
        {
            "method": method.name,
            "label": method.label,
            "zone": zone,
            "protocol": protocol,
            "hours": items[0]["hours"],
            **experiment.seed_statistics(items),
            "seconds_mean": float(np.mean([r.get("seconds", 0.0) for r in items])),
        }
        for (zone, protocol), items in sorted(groups.items())
    ]


QUICK_TABLE_II_STRIDE_H = 6  #: --quick scores Table II's forecasts made every 6th hour (a smoke run: 6x faster)


def _table_ii(plan: Plan, out: Path) -> dict[str, Any]:
    """Table II over the plan's zones (``--quick``: forecasts made every ``QUICK_TABLE_II_STRIDE_H`` hours), cached
    in OUT/table_ii.json by the shipped weights' digest."""
    import hashlib

    from tclflex.forecast.boosted import MODEL_FILE, shipped_boosted_dir
    from tclflex.forecast.evaluation import models_in, score, shipped_models, table_ii_predictors
    from tclflex.forecast.learned import district_series
    from tclflex.forecast.weights import weight_files

    own = Path(plan.weights) if plan.weights else None
    models = models_in(own) if own is not None else shipped_models()
    boosted = shipped_boosted_dir() if (shipped_boosted_dir() / MODEL_FILE).is_file() else None
    files = [(name, f) for name, w in models.items() for f in weight_files(w)]
    files += [("boosted", boosted / MODEL_FILE)] if boosted is not None else []
    digest = hashlib.sha256(b"".join(name.encode() + f.read_bytes() for name, f in files)).hexdigest()[:16]
    path = out / "table_ii.json"
    zones = [int(z) if z.isdigit() else experiment.zone_label(z) for z in plan.zones]
    stride_h = QUICK_TABLE_II_STRIDE_H if plan.quick else 1
    if path.is_file():
        stored = json.loads(path.read_text())
        if stored.get("weights") == digest and stored.get("zones") == zones and stored.get("stride_h", 1) == stride_h:
            return dict(stored)
    t0 = time.perf_counter()
    predictors = table_ii_predictors(models, boosted)
    series = [district_series(d, own) for d in map(experiment.district_data, plan.zones)]
    result = {"weights": digest, "zones": zones, "stride_h": stride_h, "scores": score(series, predictors, stride_h)}
    write_atomic(path, json.dumps(result, indent=2))
    log.info(f"Table II: forecasters scored on zones {zones} ({time.perf_counter() - t0:.1f} s)")
    return result


def select_methods(plan: Plan, names: Sequence[str] | None) -> frozenset[str]:
    """The names of the methods to run (every one when ``names`` is None); an unknown name is a ConfigError."""
    known = [m.name for m in plan.methods]
    if names is None:
        return frozenset(known)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigError(f"--methods: unknown method(s) {', '.join(unknown)}; the methods are {', '.join(known)}")
    return frozenset(names)


def reproduce(
    out: Path,
    *,
    quick: bool = False,
    workers: int | None = None,
    report_only: bool = False,
    methods: Sequence[str] | None = None,
    data: str | None = None,
    weights: str = "",
) -> dict[str, Any]:
    """Run (or finish) every method of the plan and write the report; returns the collected results.
    ``report_only``: run nothing, write the report from the passes on disk (rows with fewer seeds say so).
    ``methods``: run only these (by name); the others' passes on disk are read as with ``report_only``.
    ``data``: a district folder instead of the four zones; ``weights``: the learned forecasters' (``make_plan``)."""
    from tclflex.app.report import write_report

    _check_installed()
    plan = make_plan(quick, data, str(Path(weights).resolve()) if weights else "")
    selected = select_methods(plan, methods)
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    if n_workers < 1:
        raise ConfigError(f"--jobs must be at least 1, got {n_workers}")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    passes: dict[str, list[dict[str, Any]]] = {}
    with progress_bar(len(plan.methods), "method", "reproduce") as bar:
        for method in plan.methods:
            bar.set_postfix_str(method.label)
            read_only = report_only or method.name not in selected
            if method.kind in ("none", "rbc"):
                passes[method.name] = _deterministic(method, plan)
            elif method.kind == "oracle":
                passes[method.name] = _oracle(method, plan, out, n_workers, read_only)
            else:
                found = _run_learning(method, plan, out, n_workers, read_only)
                passes[method.name] = [r | {"seed": job.seed, "protocol": job.protocol} for job, r in found]
            bar.update(1)
    table_ii = _table_ii(plan, out)
    rows = [row for m in plan.methods for row in summarise(m, passes[m.name])]
    command = "tclflex reproduce" + (" --quick" if quick else "") + (" --report-only" if report_only else "")
    if data is not None:
        command += f" --data {data}"
    if weights:
        command += f" --weights {weights}"
    if methods is not None:
        command += " --methods " + ",".join(methods)
    made = [p.get("made") for m in plan.methods if m.kind not in ("none", "rbc") for p in passes[m.name]]
    results = {
        "meta": {
            "command": command,
            "quick": quick,
            "zones": list(plan.zones),
            "zone_labels": [experiment.zone_label(z) for z in plan.zones],
            "protocols": list(plan.protocols),
            "seeds": plan.seeds,
            "hours": plan.hours,
            "machine": machine(),
            "commit": source_commit(),
            "passes_made_at": describe_commits(made),
            "seconds_this_run": time.perf_counter() - t0,
            "finished": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            "pass_seconds_total": float(sum(p.get("seconds", 0.0) for v in passes.values() for p in v)),
        },
        "methods": [{"name": m.name, "label": m.label, "kind": m.kind,
                     "config": m.config.to_dict() if m.config is not None else None} for m in plan.methods],
        "table_ii": table_ii,
        "table_iii": rows,
        "passes": [{"method": name, **{k: p[k] for k in ("zone", "protocol", "seed", "hours", "score", "metrics")},
                    "made": p.get("made")}
                   for name, items in passes.items() for p in items],
        "paper": {"table_iii_test_split": PAPER_TABLE_III, "challenge_winner_full_year": CHALLENGE_WINNER_FULL_YEAR,
                  "figure_4_mean": PAPER_FIGURE_4_MEAN},
    }  # fmt: skip
    _write_numbers(out, results)
    write_report(out, results)
    log.info(f"report written to {out / 'report.md'} and {out / 'report.html'} ({time.perf_counter() - t0:.1f} s)")
    return results


def _write_numbers(out: Path, results: dict[str, Any]) -> None:
    write_atomic(out / "results.json", json.dumps(results, indent=2))
    with (out / "passes.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["method", "zone", "protocol", "seed", "hours", "score", *cost.SCORE_METRICS])
        for p in results["passes"]:
            writer.writerow([p["method"], p["zone"], p["protocol"], p["seed"], p["hours"], f"{p['score']:.6f}",
                             *(f"{p['metrics'][m]:.6f}" for m in cost.SCORE_METRICS)])  # fmt: skip
    with (out / "table_iii.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["method", "label", "zone", "protocol", "hours", "seeds", "score_mean", "score_std",
                         *(f"{m}_mean" for m in cost.SCORE_METRICS), "seconds_per_pass"])  # fmt: skip
        for r in results["table_iii"]:
            writer.writerow([r["method"], r["label"], r["zone"], r["protocol"], r["hours"], r["seeds"],
                             f"{r['score_mean']:.6f}", f"{r['score_std']:.6f}",
                             *(f"{r['metrics_mean'][m]:.6f}" for m in cost.SCORE_METRICS),
                             f"{r['seconds_mean']:.3f}"])  # fmt: skip
    scores = results["table_ii"]["scores"]
    with (out / "table_ii.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["target", "method", "rmse_mean", "rmse_std", "mape_mean_percent", "mape_std_percent", "n"])
        for method, targets in scores.items():
            for target, v in targets.items():
                writer.writerow([target, method, f"{v['rmse']['mean']:.6f}", f"{v['rmse']['std']:.6f}",
                                 f"{100 * v['mape']['mean']:.6f}", f"{100 * v['mape']['std']:.6f}",
                                 v["rmse"]["n"]])  # fmt: skip
