"""The perfect-foresight LP: its plan is feasible in the real dynamics, it bounds every controller, and its first
solve agrees with the same linearised problem written independently in CVXPY."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tclflex.baselines.oracle import perfect_foresight
from tclflex.core import cost
from tclflex.data import load_zone
from tclflex.forecast.base import no_storage_net_kwh
from tclflex.scheme import run_scheme, training_net_demand
from tclflex.scheme.config import BuildingsConfig, RunConfig
from tclflex.sim import District
from tclflex.sim.evaluate import evaluate_actions, policy_actions, rbc_raw_costs

FIVE_DAYS = slice(4000, 4120)


@pytest.fixture(scope="module")
def plan(zone1: District):  # type: ignore[no-untyped-def]
    return perfect_foresight(zone1, FIVE_DAYS)


def test_replayed_plan_reproduces_the_planned_load(zone1: District, plan) -> None:  # type: ignore[no-untyped-def]
    assert np.abs(plan.planned_net_kwh - plan.replayed_net_kwh).max() < 1e-6  # kWh, every hour
    again, _ = evaluate_actions(zone1, plan.actions, FIVE_DAYS, protocol="full-year")
    assert again.score == plan.evaluation.score  # the true cost of that load, by `tclflex evaluate`'s code
    assert (plan.actions[:, ~zone1.has_tank] == 0).all()


def test_bounds_the_other_controllers(zone1: District, plan) -> None:  # type: ignore[no-untyped-def]
    for policy in ("none", "rbc"):
        other, _ = evaluate_actions(zone1, policy_actions(zone1, policy, FIVE_DAYS), FIVE_DAYS, protocol="full-year")
        assert plan.evaluation.score < other.score - 10
    data = load_zone(1)
    config = RunConfig(es_enabled=False, buildings=BuildingsConfig(learn_parameters=False, parameter_spread=0.0))
    scheme = run_scheme(zone1, FIVE_DAYS, config, 0, training_net_demand(no_storage_net_kwh(data), data.month))
    assert plan.evaluation.score < scheme.evaluation.score  # the online scheme with perfect forecasts
    assert plan.iteration_scores[-1] <= plan.iteration_scores[0] + 1e-9


def test_first_solve_matches_cvxpy(zone1: District) -> None:
    """The first LP (1-load-factor linearised around the no-storage load) written again in CVXPY."""
    cp = pytest.importorskip("cvxpy")
    hours = slice(4000, 4048)
    ours = perfect_foresight(zone1, hours, iterations=1)
    sl = hours
    n = hours.stop - hours.start
    tanks = [(b, k) for b in range(zone1.n_buildings) for k in range(2) if zone1.has_tank[b, k]]
    idle = (zone1.non_shiftable_kwh[sl] - zone1.pv_kwh[sl]).sum(1) + (
        zone1.thermal_load_kwh[sl] / zone1.efficiency[sl]
    ).sum(axis=(1, 2))
    soc = cp.Variable((len(tanks), n))
    e = idle
    cons = []
    for i, (b, k) in enumerate(tanks):
        keep = 1 - zone1.loss_per_h[b, k]
        prev = cp.hstack([np.zeros(1), soc[i, :-1]])
        balance = soc[i] - keep * prev
        cons += [balance >= -zone1.thermal_load_kwh[sl, b, k], balance <= zone1.headroom_kwh[sl, b, k]]
        cons += [soc[i] >= 0, soc[i] <= zone1.capacity_kwh[b, k]]
        e = e + cp.multiply(1 / zone1.efficiency[sl, b, k], balance)
    ref = rbc_raw_costs(zone1, hours)
    days = [e[d : d + 24] for d in range(0, n, 24)]
    m0 = idle.mean() if n <= cost.LOAD_FACTOR_BLOCK_HOURS else None
    assert m0 is not None
    max0 = idle.max()
    lf = -cp.sum(e) / n / max0 + m0 / max0**2 * cp.max(e)  # the linearisation of 1 - mean / max, constant dropped
    terms = [
        cp.sum(cp.abs(cp.diff(e))) / ref["ramping"],
        lf / ref["1-load_factor"],
        sum(cp.max(d) for d in days) / len(days) / ref["average_daily_peak"],
        cp.max(e) / ref["peak_demand"],
        cp.sum(cp.pos(e)) / ref["net_electricity_consumption"],
    ]
    objective = 100 * sum(terms) / 5  # x 100: Clarabel stops short on the unscaled objective
    problem = cp.Problem(cp.Minimize(objective), cons)
    problem.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, max_iter=500)
    # two interior-point solvers from different teams; the defaults of either are good to about 1e-4 here
    assert problem.value == pytest.approx(ours.lp_objectives[0], abs=1e-3)


def test_cli_oracle_json_and_actions(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "tclflex.app.cli", "oracle", "--zone", "2", "--hours", "100:196", "--json",
         "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    [result] = json.loads(out.stdout)  # stdout holds only the JSON (HiGHS's banner silenced)
    assert set(result) == {"zone", "protocol", "hours", "score", "metrics", "raw"} and result["hours"] == 96
    replay = subprocess.run(
        [sys.executable, "-m", "tclflex.app.cli", "evaluate", "--zone", "2", "--hours", "100:196", "--json",
         "--actions", str(tmp_path / "zone2_full-year" / "actions.csv")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    assert json.loads(replay.stdout)[0]["score"] == pytest.approx(result["score"], abs=1e-9)


def test_cli_oracle_bad_hours() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "tclflex.app.cli", "oracle", "--zone", "1", "--hours", "10:11"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 2 and out.stderr.startswith("tclflex: error:") and "--hours" in out.stderr


def test_a_district_with_more_pv_than_load_is_planned(tmp_path: Path) -> None:
    """Where a block's mean net load is negative (PV beyond the load on average) the load factor's linearisation
    would reward a higher peak without bound: the plan still solves, and beats no storage and the RBC."""
    from helpers import tiny_folder
    from tclflex.data import load_folder
    from tclflex.sim import build_district

    folder = tiny_folder(tmp_path / "sunny", 1, 3, 20, 181)
    attributes = json.loads((folder / "attributes.json").read_text())
    for building in attributes.values():
        building["Solar_Power_Installed(kW)"] = 6 * building["Solar_Power_Installed(kW)"] + 150
    (folder / "attributes.json").write_text(json.dumps(attributes))
    district = build_district(load_folder(folder))
    hours = slice(0, district.n_hours - 1)
    assert no_storage_net_kwh(district.data).sum(axis=1).mean() < 0
    plan = perfect_foresight(district, hours)
    for policy in ("none", "rbc"):
        other, _ = evaluate_actions(district, policy_actions(district, policy, hours), hours, protocol="full-year")
        assert plan.evaluation.score < other.score
