"""The CSV files a user exchanges with tclflex: actions in, traces out.

Buildings are numbered i = 1..B by their position in the district's ``attributes.json``.

Actions CSV: one row per simulated hour, in order; columns ``building_{i}_cooling_storage`` and
``building_{i}_dhw_storage`` (the DHW column may be missing for a building without a hot-water tank, and is
ignored there); an ``hour`` column is allowed and ignored; rows beyond the simulated hours are ignored with
a warning. Too few rows, an unknown or missing column, a non-number, NaN or infinity raise
:class:`~tclflex.core.errors.ActionsError`.

Trace CSV: ``hour`` (the hour of the protocol's data), ``district_net_kwh``, ``building_{i}_net_kwh``,
``building_{i}_cooling_soc`` and ``building_{i}_dhw_soc`` (state of charge after the hour, a fraction
0..1; no DHW column for a building without a hot-water tank).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from tclflex.core.errors import ActionsError
from tclflex.core.io import read_text
from tclflex.core.types import FloatArray
from tclflex.sim import District, Trajectory
from tclflex.sim.district import TANK_NAMES


def action_column(building: int, tank: int) -> str:
    """``building_{i}_cooling_storage`` / ``building_{i}_dhw_storage`` for the 0-based building and tank."""
    return f"building_{building + 1}_{TANK_NAMES[tank]}_storage"


def read_actions_csv(path: str | Path, district: District, n_hours: int) -> tuple[FloatArray, list[str]]:
    """(N, B, 2) actions for N = ``n_hours`` simulated hours, and the warnings to show the user."""
    p = Path(path)
    rows = list(csv.reader(io.StringIO(read_text(p, ActionsError, "an actions CSV", encoding="utf-8-sig"))))
    if not rows:
        raise ActionsError(f"{p}: empty file (a header row is needed)")
    header = [h.strip() for h in rows[0]]
    known = {action_column(b, k): (b, k) for b in range(district.n_buildings) for k in range(2)}
    columns: dict[int, tuple[int, int]] = {}
    for c, name in enumerate(header):
        if name == "hour":
            continue
        if name not in known:
            raise ActionsError(
                f"{p}: unknown column {name!r} (expected building_{{i}}_cooling_storage or "
                f"building_{{i}}_dhw_storage, i = 1..{district.n_buildings}, or hour)"
            )
        if known[name] in columns.values():
            raise ActionsError(f"{p}: column {name!r} appears twice")
        columns[c] = known[name]
    present = set(columns.values())
    for b in range(district.n_buildings):
        for k in range(2):
            if district.has_tank[b, k] and (b, k) not in present:
                raise ActionsError(f"{p}: missing column {action_column(b, k)!r}")
    body = rows[1:]
    if len(body) < n_hours:
        raise ActionsError(f"{p}: {len(body)} rows of actions, the period simulates {n_hours} hours")
    warnings = []
    if len(body) > n_hours:
        warnings.append(f"{p}: {len(body) - n_hours} rows beyond the {n_hours} simulated hours are ignored")
    actions = np.zeros((n_hours, district.n_buildings, 2))
    for r, row in enumerate(body[:n_hours]):
        if len(row) != len(header):
            raise ActionsError(f"{p}: row {r + 1} has {len(row)} cells, the header has {len(header)}")
        for c, (b, k) in columns.items():
            cell = row[c].strip()
            try:
                value = float(cell)
            except ValueError:
                raise ActionsError(f"{p}: row {r + 1}, column {header[c]!r}: {cell!r} is not a number") from None
            if not math.isfinite(value):
                raise ActionsError(f"{p}: row {r + 1}, column {header[c]!r}: {cell!r} is not finite")
            actions[r, b, k] = value
    actions[:, ~district.has_tank] = 0.0
    return actions, warnings


def write_actions_csv(path: str | Path, district: District, actions: FloatArray) -> None:
    """Write (N, B, 2) actions in the actions-CSV layout (only the tanks that exist)."""
    names, cols = [], []
    for b in range(district.n_buildings):
        for k in range(2):
            if district.has_tank[b, k]:
                names.append(action_column(b, k))
                cols.append(actions[:, b, k])
    np.savetxt(Path(path), np.column_stack(cols), delimiter=",", header=",".join(names), comments="", fmt="%.17g")


def _trace_columns(district: District, trajectory: Trajectory) -> tuple[list[str], list[FloatArray]]:
    """The trace's columns (scenario 0): hour, the district's and every building's net load, each tank's state of
    charge (the cooling tank of every building, the hot-water tank where there is one)."""
    if trajectory.soc_kwh is None or trajectory.building_net_kwh is None:
        raise ValueError("the trajectory was not recorded (simulate(..., record=True))")
    n = trajectory.district_net_kwh.shape[1]
    names = ["hour", "district_net_kwh"] + [f"building_{b + 1}_net_kwh" for b in range(district.n_buildings)]
    cols: list[FloatArray] = [
        np.arange(trajectory.start, trajectory.start + n, dtype=np.float64),
        trajectory.district_net_kwh[0],
        *trajectory.building_net_kwh[0].T,
    ]
    with np.errstate(divide="ignore", invalid="ignore"):
        soc = np.where(district.capacity_kwh > 0, trajectory.soc_kwh[0] / district.capacity_kwh, 0.0)  # (N, B, 2)
    for b in range(district.n_buildings):
        for k in range(2):
            if k == 0 or district.has_tank[b, k]:
                names.append(f"building_{b + 1}_{TANK_NAMES[k]}_soc")
                cols.append(soc[:, b, k])
    return names, cols


def write_trace(path: str | Path, district: District, trajectory: Trajectory) -> Path:
    """Write a recorded trajectory (scenario 0): Parquet where ``path`` ends in ``.parquet`` (float64 columns, the
    hour an integer, zstd; a zone's year is 1.4 MB against the CSV's 2.5 MB, with every digit kept), else CSV
    (10 significant digits). Read it back with :func:`read_trace`."""
    path = Path(path)
    names, cols = _trace_columns(district, trajectory)
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        arrays = [pa.array(cols[0].astype(np.int64))] + [pa.array(c) for c in cols[1:]]
        tmp = path.with_suffix(".parquet.tmp")
        pq.write_table(pa.table(arrays, names=names), tmp, compression="zstd")
        tmp.replace(path)
        return path
    table = np.column_stack(cols)
    fmt = ["%d"] + ["%.10g"] * (table.shape[1] - 1)
    np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt=fmt)
    return path


def read_trace(path: str | Path) -> dict[str, FloatArray]:
    """A trace (``tclflex evaluate --trace-out``, a run's ``trace.parquet`` or ``trace.csv``), or any of the run's
    CSV tables (``learning_curve.csv``, ``parameter_error.csv``), as named columns of floats."""
    path = Path(path)
    try:
        if path.suffix == ".parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            return {name: np.asarray(table.column(name).to_numpy(), dtype=np.float64) for name in table.column_names}
        with path.open() as handle:
            names = next(csv.reader(handle))
        values = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except FileNotFoundError:
        raise ActionsError(f"{path}: file not found") from None
    except (OSError, ValueError, StopIteration) as exc:
        raise ActionsError(f"{path}: not a readable trace ({type(exc).__name__})") from None
    if values.size == 0:
        values = np.zeros((0, len(names)))
    return {name: values[:, k] for k, name in enumerate(names)}
