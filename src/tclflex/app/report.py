"""The report of ``tclflex reproduce``: Markdown and a self-contained HTML page from the same blocks, with PNG
figures (matplotlib, Agg backend). Every number in the tables comes from ``results.json`` (the CSV files hold
the same numbers); the figures read the passes' files under ``OUT/runs``.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tclflex.app.experiment import district_data
from tclflex.app.experiment import zone_label as _label
from tclflex.app.files import read_trace
from tclflex.core import cost
from tclflex.core.types import FloatArray
from tclflex.sim.evaluate import evaluate_actions, policy_actions, protocol_period

METRIC_LABELS = {
    "ramping": "ramping",
    "1-load_factor": "1 - load factor",
    "average_daily_peak": "daily peak",
    "peak_demand": "annual peak",
    "net_electricity_consumption": "net consumption",
}
TARGET_LABELS = {
    "total_load_kwh": "total load [kWh]",
    "dhw_load_kwh": "hot water [kWh]",
    "cooling_load_kwh": "cooling [kWh]",
    "solar_w_per_kw": "solar [W/kW]",
}
MONTHS = ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec")
OURS = ("ours_seq2seq", "ours_oracle", "ours_flex_seq2seq", "ours_flex_oracle", "flex_no_es_seq2seq",
        "flex_no_es_oracle", "flex_no_es_seq2seq_yday", "mpc_oracle", "mpc_seq2seq_weekly",
        "mpc_seq2seq_district")  # fmt: skip
FIGURE_4 = ("perfect_foresight", "ours_seq2seq", "ours_flex_seq2seq", "flex_no_es_seq2seq", "mpc_seq2seq_district")
NET_LOAD = ("perfect_foresight", "ours_seq2seq", "mpc_seq2seq_district")  # beside no storage and the RBC
LEARNING = ("ours_seq2seq", "ours_flex_seq2seq", "flex_no_es_seq2seq")


def _name(zone: str) -> str:
    """A district in a table or a figure: "zone 1", or a folder's name."""
    return f"zone {zone}" if zone.isdigit() else _label(zone)


@dataclass
class Doc:
    """Blocks rendered both to Markdown and to HTML: ("h", level, text), ("p", text), ("table", header, rows),
    ("img", path, caption)."""

    blocks: list[tuple[Any, ...]] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
        self.blocks.append(("table", list(header), [list(r) for r in rows]))

    def img(self, path: Path, caption: str) -> None:
        self.blocks.append(("img", path, caption))

    def markdown(self, root: Path) -> str:
        out = []
        for block in self.blocks:
            if block[0] == "h":
                out.append("#" * block[1] + " " + block[2])
            elif block[0] == "p":
                out.append(block[1])
            elif block[0] == "table":
                header, rows = block[1], block[2]
                lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
                lines += ["| " + " | ".join(r) + " |" for r in rows]
                out.append("\n".join(lines))
            else:
                alt = block[2].replace("[", "(").replace("]", ")")
                out.append(f"![{alt}]({block[1].relative_to(root).as_posix()})\n\n*{block[2]}*")
        return "\n\n".join(out) + "\n"

    def html(self) -> str:
        body = []
        for block in self.blocks:
            if block[0] == "h":
                body.append(f"<h{block[1]}>{html.escape(block[2])}</h{block[1]}>")
            elif block[0] == "p":
                body.append(f"<p>{html.escape(block[1])}</p>")
            elif block[0] == "table":
                head = "".join(f"<th>{html.escape(c)}</th>" for c in block[1])
                rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in block[2])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            else:
                data = base64.b64encode(block[1].read_bytes()).decode()
                body.append(f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(block[2])}">'
                            f"<figcaption>{html.escape(block[2])}</figcaption></figure>")  # fmt: skip
        style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
                 "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
                 "text-align:right}th{background:#eee}img{max-width:100%}figcaption{font-style:italic}")  # fmt: skip
        return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>tclflex reproduce</title>"
                f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")  # fmt: skip


def cell(mean: float, std: float | None) -> str:
    """A table cell: ``mean +- std`` with two decimals (the std left out when there is none)."""
    return f"{mean:.2f}" if std is None else f"{mean:.2f} +- {std:.2f}"


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return path


def _protocol_label(protocol: str, hours: str | None) -> str:
    return protocol + (f", hours {hours}" if hours else "")


def _rows_by(results: dict[str, Any]) -> dict[tuple[str, str, str], dict[str, Any]]:
    return {(r["method"], r["zone"], r["protocol"]): r for r in results["table_iii"]}


def _score_cell(row: dict[str, Any], seeds_planned: int) -> str:
    text = cell(row["score_mean"], row["score_std"] if row["seeds"] > 1 else None)
    return text + (f" ({row['seeds']} seeds)" if row["seeds"] < seeds_planned else "")


def table_iii_rows(results: dict[str, Any], protocol: str) -> tuple[list[str], list[list[str]]]:
    """Table III of one protocol: our rows (mean +- std over seeds) and the paper's beside them."""
    zones = results["meta"]["zones"]
    by = _rows_by(results)
    header = ["method", *(_name(z) for z in zones), "mean"]
    rows = []
    for m in results["methods"]:
        found = [by.get((m["name"], _label(z), protocol)) for z in zones]
        if not any(found):
            continue
        learning = m["kind"] not in ("oracle", "none", "rbc")
        cells = [_score_cell(r, results["meta"]["seeds"] if learning else 1) if r else "-" for r in found]
        means = [r["score_mean"] for r in found if r]
        rows.append([m["label"], *cells, f"{np.mean(means):.2f}" if len(means) == len(zones) else "-"])
    if results["meta"]["hours"] is not None or not all(z.isdigit() for z in zones):
        return header, rows  # the published figures are the four zones', over the whole protocol period
    zone_index = [int(z) - 1 for z in zones]
    if protocol == "test-split":
        labels = {"no_storage": "paper: No storage", "td3": "paper: TD3", "ppo": "paper: PPO",
                  "ours_seq2seq": "paper: Ours"}  # fmt: skip
        for name, label in labels.items():
            values = [results["paper"]["table_iii_test_split"][name][k] for k in zone_index]
            rows.append([label, *(cell(v[0], v[1]) for v in values), f"{np.mean([v[0] for v in values]):.2f}"])
    else:
        values = [results["paper"]["challenge_winner_full_year"][k] for k in zone_index]
        rows.append(["2020 challenge winner (PikaPika)", *(f"{v:.2f}" for v in values), f"{np.mean(values):.2f}"])
    return header, rows


def table_ii_rows(results: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    from tclflex.forecast.evaluation import PAPER_TABLE_II

    scores = results["table_ii"]["scores"]
    rows = []
    for target, label in TARGET_LABELS.items():
        for method, targets in scores.items():
            r, m = targets[target]["rmse"], targets[target]["mape"]
            rows.append([label, method, cell(r["mean"], r["std"]), cell(100 * m["mean"], 100 * m["std"]) + " %"])
        paper = PAPER_TABLE_II[target]
        rows.append([label, "paper", paper["rmse"], paper["mape"]])
    return ["target", "method", "RMSE", "MAPE"], rows


def figure_4(results: dict[str, Any], protocol: str, path: Path) -> Path:
    """The cost broken down by objective, per zone: RBC (100) and ours, as bars."""
    plt = _pyplot()
    zones = results["meta"]["zones"]
    by = _rows_by(results)
    methods = [("rbc", "RBC"), *((m["name"], m["label"]) for m in results["methods"] if m["name"] in FIGURE_4)]
    fig, axes = plt.subplots(1, len(zones), figsize=(3.6 * len(zones) + 1, 3.8), sharey=True, squeeze=False)
    x = np.arange(len(cost.SCORE_METRICS))
    width = 0.8 / len(methods)
    for ax, zone in zip(axes[0], zones, strict=True):
        for k, (name, label) in enumerate(methods):
            row = by.get((name, _label(zone), protocol))
            if row is None:
                continue
            values = [row["metrics_mean"][m] for m in cost.SCORE_METRICS]
            ax.bar(x + (k - (len(methods) - 1) / 2) * width, values, width, label=label)
        paper = [results["paper"]["figure_4_mean"][m] for m in cost.SCORE_METRICS]
        ax.scatter(x, paper, marker="_", s=400, color="black", zorder=3, label="paper (mean of zones)")
        ax.set_xticks(x, [METRIC_LABELS[m] for m in cost.SCORE_METRICS], rotation=35, ha="right")
        ax.set_title(_name(zone))
        ax.axhline(100, color="grey", lw=0.8)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("cost relative to the RBC (x 100)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.suptitle(f"Cost by objective ({_protocol_label(protocol, results['meta']['hours'])}; mean over seeds)")
    fig.tight_layout()
    ncol = min(len(labels), 3 if len(zones) == 1 else len(labels))
    fig.legend(handles, labels, fontsize=8, loc="upper center", ncol=ncol, bbox_to_anchor=(0.5, 0.0))
    return _save(fig, path)


def _week_start(month: NDArray[np.int64], hours: slice, months: set[int]) -> int | None:
    """The first midnight of the period in one of ``months`` with a whole week after it, else None."""
    for start in range(hours.start, hours.stop - 168 + 1, 24):
        if int(month[start]) in months:
            return start
    return None


@dataclass
class ZoneTraces:
    """District net load and tank charge over a protocol's period: no storage, RBC, and ours from seed 0's trace."""

    zone: str
    month: NDArray[np.int64]
    hours: slice
    net_kwh: dict[str, FloatArray]  # label -> (N,)
    ours_trace: dict[str, FloatArray] | None


def zone_traces(results: dict[str, Any], out: Path, zone: str, protocol: str) -> ZoneTraces:
    district, hours = protocol_period(district_data(zone), protocol, results["meta"]["hours"])
    net = {}
    for policy, label in (("none", "no storage"), ("rbc", "RBC")):
        _, trajectory = evaluate_actions(district, policy_actions(district, policy, hours), hours, protocol=protocol)
        net[label] = trajectory.district_net_kwh[0]
    ours_trace = None
    for m in results["methods"]:
        seed0 = out / "runs" / m["name"] / f"zone{_label(zone)}_{protocol}" / "seed0"
        path = next((seed0 / f"trace.{ext}" for ext in ("parquet", "csv") if (seed0 / f"trace.{ext}").is_file()), seed0)
        if m["name"] in NET_LOAD and path.is_file():
            trace = read_trace(path)
            net[m["label"]] = trace["district_net_kwh"]
            if ours_trace is None and m["name"] in OURS:
                ours_trace = trace
    return ZoneTraces(zone, district.data.month, hours, net, ours_trace)


def _weeks(traces: ZoneTraces) -> list[tuple[str, int]]:
    found = []
    for season, months in (("summer", {7, 8}), ("winter", {1, 2})):
        start = _week_start(traces.month, traces.hours, months)
        if start is not None:
            found.append((season, start))
    if not found:
        found.append(("first week", traces.hours.start))
    return found


def figure_net_load(all_traces: Sequence[ZoneTraces], protocol: str, path: Path) -> Path:
    plt = _pyplot()
    n_cols = max(len(_weeks(t)) for t in all_traces)
    fig, axes = plt.subplots(len(all_traces), n_cols, figsize=(6.5 * n_cols, 2.6 * len(all_traces) + 0.6),
                             squeeze=False)  # fmt: skip
    for row, traces in zip(axes, all_traces, strict=True):
        for ax, (season, start) in zip(row, _weeks(traces), strict=False):
            i0 = start - traces.hours.start
            n = min(168, traces.hours.stop - start)
            for label, values in traces.net_kwh.items():
                style = {"no storage": (":", "grey"), "RBC": ("--", "tab:red")}.get(label, ("-", None))
                if label.startswith("Perfect foresight"):
                    style = ("-.", "black")
                ax.plot(np.arange(n), values[i0 : i0 + n], ls=style[0], color=style[1], lw=1.1, label=label)
            ax.set_title(f"{_name(traces.zone)}, {season}: 7 days from the first midnight of "
                         f"{MONTHS[int(traces.month[start]) - 1]} in the period", fontsize=9)  # fmt: skip
            ax.set_xlabel("hour of the week")
            ax.set_ylabel("district net load [kWh/h]")
            ax.set_xticks(np.arange(0, n + 1, 24))
            ax.grid(alpha=0.3)
        for ax in row[len(_weeks(traces)) :]:
            ax.axis("off")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"District net electricity, one week ({protocol}; ours: seed 0)")
    fig.tight_layout()
    return _save(fig, path)


def figure_soc(traces: ZoneTraces, protocol: str, path: Path, n_buildings: int = 3) -> Path:
    plt = _pyplot()
    assert traces.ours_trace is not None
    trace = traces.ours_trace
    season, start = _weeks(traces)[0]
    i0 = start - traces.hours.start
    n = min(168, traces.hours.stop - start)
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.4), sharey=True)
    for ax, tank in zip(axes, ("cooling", "dhw"), strict=True):
        shown = 0
        for b in range(1, 10):
            col = f"building_{b}_{tank}_soc"
            if col in trace and shown < n_buildings and trace[col].max() > 0:
                ax.plot(np.arange(n), trace[col][i0 : i0 + n], lw=1.1, label=f"building {b}")
                shown += 1
        ax.set_title(f"{'chilled-water' if tank == 'cooling' else 'hot-water'} tank", fontsize=10)
        ax.set_xlabel("hour of the week")
        ax.set_xticks(np.arange(0, n + 1, 24))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("state of charge [fraction of capacity]")
    fig.suptitle(f"Tank state of charge under ours, {_name(traces.zone)}, {season} week ({protocol}; seed 0)")
    fig.tight_layout()
    return _save(fig, path)


def figure_learning(results: dict[str, Any], out: Path, method: str, protocol: str, path: Path) -> Path | None:
    """The aggregator's daily cost over the pass and the building parameters' error over the days."""
    plt = _pyplot()
    zones = results["meta"]["zones"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6))
    drawn = False
    for zone in zones:
        folder = out / "runs" / method / f"zone{_label(zone)}_{protocol}"
        curves = sorted(folder.glob("seed*/learning_curve.csv"))
        errors = sorted(folder.glob("seed*/parameter_error.csv"))
        if not curves:
            continue
        daily = np.mean([read_trace(c)["day_relative_cost"] for c in curves], axis=0)
        window = min(7, len(daily))
        smooth = np.convolve(daily, np.ones(window) / window, mode="valid")
        axes[0].plot(np.arange(window - 1, len(daily)), smooth, lw=1.1, label=_name(zone))
        if errors:
            tables = [read_trace(e) for e in errors]
            if len(tables[0]["day"]) > 0:
                names = [k for k in tables[0] if k != "day"]
                err = np.mean([[t[k] for k in names] for t in tables], axis=(0, 1))
                axes[1].plot(tables[0]["day"], 100 * err, lw=1.1, label=_name(zone))
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    axes[0].set_xlabel("day of the pass")
    axes[0].set_ylabel("day's cost relative to the RBC (x 100)")
    axes[0].set_title(f"aggregator: daily cost (mean over seeds, {min(7, window)}-day mean)", fontsize=10)
    axes[0].axhline(100, color="grey", lw=0.8)
    axes[1].set_xlabel("day of the pass")
    axes[1].set_ylabel("mean relative error of kappa [%]")
    axes[1].set_title("building models: parameter error (mean over parameters and seeds)", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    label = next(m["label"] for m in results["methods"] if m["name"] == method)
    fig.suptitle(f"Learning over the pass: {label} ({_protocol_label(protocol, results['meta']['hours'])})")
    fig.tight_layout()
    return _save(fig, path)


def write_report(out: Path, results: dict[str, Any]) -> None:
    """Write report.md, report.html and figures/*.png from the collected results and the passes' files."""
    from tclflex.core.io import write_atomic

    meta = results["meta"]
    figures = out / "figures"
    for stale in figures.glob("*.png"):  # the report's own figures only: every one is drawn again below
        stale.unlink()
    doc = Doc()
    doc.h(1, "tclflex: reproducing Chen et al. (2020)")
    doc.p(f"Made by `{meta['command']}` on {meta['finished']} ({meta['machine']}) at commit "
          f"{meta.get('commit') or 'unknown (not a git checkout)'}; the passes it reads were made at "
          f"{meta.get('passes_made_at') or 'unrecorded commits'}. Districts: {', '.join(map(_name, meta['zones']))}; "
          f"protocols {', '.join(meta['protocols'])}; {meta['seeds']} seed(s) per learning method"
          + (f"; hours {meta['hours']} of the protocol's data" if meta["hours"] else "")
          + f". This run took {meta['seconds_this_run']:.0f} s; the passes on disk took "
          f"{meta['pass_seconds_total']:.0f} s of CPU in all (a rerun reuses finished passes).")  # fmt: skip
    doc.p("Costs are the 2020 CityLearn score: the mean of five objectives, each relative to the rule-based "
          "controller (RBC) over the same hours, x 100 (below 100 beats the RBC). Learning methods learn online "
          "during the one scored pass; mean +- std over seeds.")  # fmt: skip
    doc.h(2, "Table III: cost relative to the RBC")
    for protocol in meta["protocols"]:
        header, rows = table_iii_rows(results, protocol)
        doc.h(3, _protocol_label(protocol, meta["hours"]))
        doc.table(header, rows)
    doc.p("The paper scored its controller, TD3 and PPO on the test split; its No storage row matches the full "
          "year. The challenge winner's figures are those published for the 2020 challenge.")  # fmt: skip
    doc.h(2, "Table II: forecasters on the even months")
    header, rows = table_ii_rows(results)
    doc.table(header, rows)
    stride_h = results["table_ii"].get("stride_h", 1)
    every = "every hour" if stride_h == 1 else f"every {stride_h} hours (--quick)"
    doc.p(f"Zones {results['table_ii']['zones']}; 12-hour horizon, forecasts made {every}; mean +- std over "
          "buildings (solar: over zones); MAPE over hours whose actual exceeds 5 % of the series' "
          "maximum.")  # fmt: skip
    doc.h(2, "Figure 4: cost by objective")
    for protocol in meta["protocols"]:
        doc.img(figure_4(results, protocol, figures / f"figure4_{protocol}.png"),
                f"Each objective relative to the RBC (x 100), per zone ({protocol}); the black marks are the "
                "paper's means over the zones (its Figure 4 text).")  # fmt: skip
    doc.h(2, "District net load and tank charge")
    for protocol in meta["protocols"]:
        traces = [zone_traces(results, out, z, protocol) for z in meta["zones"]]
        doc.img(figure_net_load(traces, protocol, figures / f"net_load_week_{protocol}.png"),
                f"District net electricity [kWh/h] over a summer and a winter week ({protocol}).")  # fmt: skip
        with_ours = [t for t in traces if t.ours_trace is not None]
        if with_ours:
            doc.img(figure_soc(with_ours[0], protocol, figures / f"soc_week_{protocol}.png"),
                    f"Tank state of charge [fraction of capacity] of three buildings under ours, zone "
                    f"{_name(with_ours[0].zone)} ({protocol}).")  # fmt: skip
    doc.h(2, "Learning over the pass")
    for protocol in meta["protocols"]:
        for method in LEARNING:
            fig = figure_learning(results, out, method, protocol, figures / f"learning_{method}_{protocol}.png")
            if fig is not None:
                caption = (
                    "Left: each day's cost relative to the RBC on that day (x 100; the aggregator's ES return "
                    f"is its negative); right: the building models' parameter error [%] ({method}, {protocol})."
                )
                doc.img(fig, caption)
    doc.h(2, "Files")
    doc.p("results.json holds every number above; passes.csv one row per pass; table_iii.csv and table_ii.csv the "
          "tables; runs/ each method's passes (result.json, learning_curve.csv, parameter_error.csv, and for seed 0 "
          "actions.csv and trace.parquet).")  # fmt: skip
    write_atomic(out / "report.md", doc.markdown(out))
    write_atomic(out / "report.html", doc.html())
