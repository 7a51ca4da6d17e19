"""The tracking QP: the fast path against CVXPY (Clarabel), by hand, and on bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from tclflex.control import qp_active_set
from tclflex.control.qp import Status, TrackingProblem, solve, solver_names
from tclflex.core.errors import ConfigError
from tclflex.scheme.tracking import record_qp_instances
from tclflex.sim import District


def random_problems(rng: np.random.Generator, n: int, horizon: int = 12) -> TrackingProblem:
    eff = np.stack([rng.uniform(2, 12, (n, horizon)), rng.uniform(0.85, 0.95, (n, 1)).repeat(horizon, 1)], -1)
    load = rng.uniform(0, 50, (n, horizon, 2))
    rated = rng.uniform(5, 20, (n, 1, 2))
    cap = rng.uniform(10, 200, (n, 2))
    has = np.ones((n, 2), dtype=bool)
    has[rng.uniform(size=n) < 0.3, 1] = False
    return TrackingProblem(
        request_kwh=rng.normal(0, 15, (n, horizon)),
        efficiency=eff,
        u_low_kwh=-load,
        u_high_kwh=np.maximum(eff * rated - load, 0.0),
        x0_kwh=rng.uniform(0, 1, (n, 2)) * cap,
        capacity_kwh=cap,
        decay=np.tile([0.994, 0.992], (n, 1)),
        has_tank=has,
    )


def assert_agree(problem: TrackingProblem) -> None:
    fast = solve(problem, "active-set")
    ref = solve(problem, "cvxpy")
    assert fast.optimal.all() and ref.optimal.all()
    rel = np.abs(fast.objective - ref.objective) / np.maximum(np.abs(ref.objective), 1e-9)
    assert rel.max() <= 1e-7
    assert np.abs(fast.u_kwh - ref.u_kwh).max() <= 1e-3
    assert problem.max_violation(fast.u_kwh).max() <= 1e-8


def test_registry() -> None:
    assert {"active-set", "cvxpy"} <= set(solver_names())
    with pytest.raises(ConfigError, match="QP solver must be one of"):
        solve(random_problems(np.random.default_rng(0), 1), "gurobi")


@pytest.mark.parametrize("horizon", [1, 4, 12])
def test_random_instances_agree_with_cvxpy(horizon: int) -> None:
    assert_agree(random_problems(np.random.default_rng(horizon), 40, horizon))


def test_real_instances_agree_with_cvxpy(zone1: District) -> None:
    problems = record_qp_instances(zone1, slice(4300, 4320))  # summer days, the paper's initial aggregator
    assert_agree(problems)


def test_parallel_and_serial_kernels_are_identical(monkeypatch: pytest.MonkeyPatch) -> None:
    problem = random_problems(np.random.default_rng(9), 100)
    parallel = solve(problem, "active-set")
    monkeypatch.setattr(qp_active_set, "PARALLEL_MIN_PROBLEMS", 10**9)
    serial = solve(problem, "active-set")
    np.testing.assert_array_equal(parallel.u_kwh, serial.u_kwh)


def one_tank(request: list[float], lo: float, hi: float, x0: float, cap: float, eff: float = 4.0) -> TrackingProblem:
    t = len(request)
    return TrackingProblem(
        request_kwh=np.array([request]),
        efficiency=np.full((1, t, 2), eff),
        u_low_kwh=np.full((1, t, 2), lo),
        u_high_kwh=np.full((1, t, 2), hi),
        x0_kwh=np.array([[x0, 0.0]]),
        capacity_kwh=np.array([[cap, 1.0]]),
        decay=np.array([[1.0, 1.0]]),
        has_tank=np.array([[True, False]]),
    )


def test_hand_computed_solutions() -> None:
    # unconstrained: u = m DeltaP / (m^2 + eps), m = 1/eta
    sol = solve(one_tank([1.0, -0.5], lo=-100, hi=100, x0=50, cap=100), "active-set")
    m, eps = 0.25, 1e-6
    np.testing.assert_allclose(sol.u_kwh[0, :, 0], np.array([1.0, -0.5]) * m / (m * m + eps), rtol=1e-12)
    # the device bound: asking for 10 kWh of electricity (40 kWh thermal) with 8 kWh of headroom; the default
    # solver is the active-set one
    sol = solve(one_tank([10.0], lo=-5, hi=8, x0=0, cap=100))
    assert sol.u_kwh[0, 0, 0] == pytest.approx(8.0, abs=1e-12)
    # the tank bound: 30 kWh thermal asked, 20 kWh of room left in the tank
    sol = solve(one_tank([7.5], lo=-50, hi=50, x0=80, cap=100), "active-set")
    assert sol.u_kwh[0, 0, 0] == pytest.approx(20.0, abs=1e-12)
    # an empty tank cannot discharge
    sol = solve(one_tank([-3.0, -3.0], lo=-50, hi=50, x0=0, cap=100), "active-set")
    np.testing.assert_allclose(sol.u_kwh[0, :, 0], 0.0, atol=1e-12)


def test_bad_inputs_give_status_and_feasible_fallback() -> None:
    base = random_problems(np.random.default_rng(1), 3)
    request = base.request_kwh.copy()
    request[0, 4] = np.nan  # a NaN forecast
    low = base.u_low_kwh.copy()
    low[1, 2, 0] = base.u_high_kwh[1, 2, 0] + 1.0  # inconsistent bounds
    high = base.u_high_kwh.copy()
    high[2, :, 0] = -5.0  # the model says the device must discharge 5 kWh every hour: the tank runs dry
    x0 = base.x0_kwh.copy()
    x0[2, 0] = 10.0
    problem = TrackingProblem(
        request, base.efficiency, low, high, x0, base.capacity_kwh, base.decay, base.has_tank, base.eps
    )
    for name in ("active-set", "cvxpy"):
        sol = solve(problem, name)
        assert sol.status.tolist() == [Status.INVALID_INPUT, Status.INFEASIBLE, Status.INFEASIBLE]
        assert np.isfinite(sol.u_kwh).all()
        # the fallback keeps every constraint wherever the problem's own bounds allow it
        assert problem.max_violation(sol.u_kwh)[0] == 0.0
        states = problem.states(sol.u_kwh)
        assert (states[problem.has_tank[:, None, :].repeat(12, 1)] >= -1e-12).all()


def test_boundary_errors() -> None:
    base = random_problems(np.random.default_rng(2), 2)
    with pytest.raises(ConfigError, match="horizon"):
        TrackingProblem(
            np.zeros((2, 0)), np.zeros((2, 0, 2)), np.zeros((2, 0, 2)), np.zeros((2, 0, 2)),
            base.x0_kwh, base.capacity_kwh, base.decay, base.has_tank,
        )  # fmt: skip
    with pytest.raises(ConfigError, match="eps"):
        TrackingProblem(
            base.request_kwh, base.efficiency, base.u_low_kwh, base.u_high_kwh,
            base.x0_kwh, base.capacity_kwh, base.decay, base.has_tank, eps=0.0,
        )  # fmt: skip
    zero_cap = TrackingProblem(
        base.request_kwh, base.efficiency, base.u_low_kwh, base.u_high_kwh,
        base.x0_kwh, np.zeros((2, 2)), base.decay, base.has_tank,
    )  # fmt: skip
    assert (solve(zero_cap, "active-set").status == Status.INVALID_INPUT).all()


def test_parametrised_cvxpy_agrees() -> None:
    from tclflex.control.qp_cvxpy import ParametrisedCvxpy

    problem = random_problems(np.random.default_rng(21), 12)
    fast = solve(problem, "active-set")
    param = ParametrisedCvxpy()(problem)
    assert param.optimal.all()
    assert np.abs(param.u_kwh - fast.u_kwh).max() <= 1e-3


def test_fallback_by_hand() -> None:
    """The fallback (``_fallback``): hour by hour the input nearest 0 within the device's bounds and the tank's,
    NaN bounds ignored, the tank's own bounds where the two contradict each other."""
    fallback = qp_active_set._fallback

    def run(lo: list[float], hi: list[float], x0: float, cap: float = 100.0, decay: float = 1.0) -> list[float]:
        out = np.zeros(len(lo))
        fallback(np.array(lo), np.array(hi), x0, cap, decay, out)
        return out.tolist()

    assert run([-5.0], [8.0], 50.0) == [0.0]  # 0 allowed: nothing moves
    assert run([5.0], [8.0], 50.0) == [5.0]  # the device must charge at least 5
    assert run([-5.0, -5.0], [-3.0, -3.0], 10.0) == [-3.0, -3.0]  # ... or discharge at least 3, the tank holds 10
    # 6 kWh, then 6 of the 4 left: the device contradicts the tank, 0 within the tank's own bounds
    assert run([-9.0, -9.0], [-6.0, -6.0], 10.0) == [-6.0, 0.0]
    # charging 5 into a tank with 2 of room (98 of 100): the device contradicts the tank; within the tank: 0
    assert run([5.0], [50.0], 98.0) == [0.0]
    assert run([30.0], [50.0], 80.0) == [0.0]  # 30 into 20 of room
    assert run([30.0], [50.0], 80.0, decay=0.5) == [30.0]  # the tank kept 40 of its 80: 60 of room
    assert run([np.nan, 4.0], [np.nan, np.nan], 50.0) == [0.0, 4.0]  # NaN bounds ignored
    assert run([2.0], [3.0], np.nan) == [2.0]  # a NaN state read as an empty tank:
    assert run([-5.0], [-1.0], np.nan) == [0.0]  # it cannot discharge the 1 asked, so 0 within the tank
    assert run([3.0], [3.0], 50.0) == [3.0]  # bounds that meet: that input
    assert run([-4.0], [np.inf], 10.0, cap=np.nan, decay=np.nan) == [0.0]


@pytest.mark.parametrize(
    ("field", "value"),
    [("decay", 0.0), ("decay", -0.5), ("decay", 1.5), ("efficiency", 0.0), ("efficiency", -0.5),
     ("u_low_kwh", np.nan), ("u_high_kwh", np.inf), ("x0_kwh", np.nan), ("capacity_kwh", -1.0)],
)  # fmt: skip
def test_each_invalid_input_is_refused(field: str, value: float) -> None:
    """One invalid number in one problem of a batch: that problem's status is INVALID_INPUT (its fallback feasible
    wherever its own bounds allow), the others' OPTIMAL, as CVXPY finds them."""
    base = random_problems(np.random.default_rng(5), 3, horizon=4)
    arrays = {name: getattr(base, name).copy() for name in ("efficiency", "u_low_kwh", "u_high_kwh", "x0_kwh",
                                                            "capacity_kwh", "decay")}  # fmt: skip
    target = arrays[field]
    target[(1, 0) if target.ndim == 2 else (1, 2, 0)] = value  # the first tank of the second problem
    problem = TrackingProblem(request_kwh=base.request_kwh, has_tank=base.has_tank, eps=base.eps, **arrays)
    sol = solve(problem, "active-set")
    assert sol.status.tolist() == [Status.OPTIMAL, Status.INVALID_INPUT, Status.OPTIMAL]
    assert np.isfinite(sol.u_kwh).all()


def test_iterations_count_the_active_set_steps() -> None:
    """No bound met: the unconstrained minimum, no step; one device bound met: one step adds it."""
    assert solve(one_tank([1.0, -0.5], lo=-100, hi=100, x0=50, cap=100), "active-set").iterations.tolist() == [0]
    assert solve(one_tank([10.0], lo=-5, hi=8, x0=0, cap=100), "active-set").iterations.tolist() == [1]


@pytest.mark.parametrize("seed", [0, 1])
def test_small_tanks_and_large_requests_agree_with_cvxpy(seed: int) -> None:
    """Tanks of 0.1-10 kWh, empty, half full or full, and requests up to 20x the usual: the active set still ends at
    CVXPY's optimum (its tolerances scale with the problem's bounds, a capacity below 1 kWh is a tank)."""
    rng = np.random.default_rng(100 + seed)
    base = random_problems(rng, 30, 6)
    cap = base.capacity_kwh * rng.choice([0.01, 0.05], size=(30, 1))
    x0 = rng.choice([0.0, 0.5, 1.0], size=cap.shape) * cap
    request = base.request_kwh * rng.choice([1.0, 5.0, 20.0], size=(30, 1))
    assert (cap[base.has_tank] < 1.0).any()
    assert_agree(TrackingProblem(request, base.efficiency, base.u_low_kwh, base.u_high_kwh, x0, cap, base.decay,
                                 base.has_tank, base.eps))  # fmt: skip


def test_a_heater_whose_efficiency_varies_by_the_hour_agrees_with_cvxpy() -> None:
    """Both devices' efficiencies varying hour by hour (the hourly 2x2 blocks read each tank's own)."""
    rng = np.random.default_rng(31)
    base = random_problems(rng, 20, 6)
    eff = base.efficiency.copy()
    eff[..., 1] = rng.uniform(0.6, 3.0, eff[..., 1].shape)
    assert_agree(TrackingProblem(base.request_kwh, eff, base.u_low_kwh, base.u_high_kwh, base.x0_kwh,
                                 base.capacity_kwh, base.decay, base.has_tank, base.eps))  # fmt: skip


def test_buildings_without_tanks_in_a_batch() -> None:
    """A building without tanks has nothing to plan (OPTIMAL, u = 0) and does not stop the batch: the problems after
    it are solved as alone; bounds that meet (lo = hi) are a fixed input, not a contradiction."""
    base = random_problems(np.random.default_rng(41), 3)
    has = base.has_tank.copy()
    has[1] = False
    problem = TrackingProblem(base.request_kwh, base.efficiency, base.u_low_kwh, base.u_high_kwh, base.x0_kwh,
                              base.capacity_kwh, base.decay, has, base.eps)  # fmt: skip
    sol = solve(problem, "active-set")
    assert sol.status.tolist() == [Status.OPTIMAL] * 3
    np.testing.assert_array_equal(sol.u_kwh[1], 0.0)
    ref = solve(problem, "cvxpy")
    assert np.abs(sol.u_kwh - ref.u_kwh).max() <= 1e-3
    assert np.abs(sol.u_kwh[2]).max() > 1.0
    fixed = solve(one_tank([5.0, 5.0], lo=2.0, hi=2.0, x0=0, cap=100), "active-set")
    assert fixed.status.tolist() == [Status.OPTIMAL]
    np.testing.assert_allclose(fixed.u_kwh[0, :, 0], 2.0)


def test_a_problem_that_cannot_be_solved_gets_the_fallback() -> None:
    """A NaN request: INVALID_INPUT, and the hour's inputs are the fallback's (the input nearest 0 within the
    bounds: the 2 kWh the device must charge), not the solver's."""
    sol = solve(one_tank([np.nan, 1.0], lo=2.0, hi=10.0, x0=0, cap=100), "active-set")
    assert sol.status.tolist() == [Status.INVALID_INPUT]
    np.testing.assert_allclose(sol.u_kwh[0, :, 0], [2.0, 2.0])


def test_a_tank_that_runs_dry_is_proved_infeasible() -> None:
    """The device must discharge 5 kWh an hour from a tank holding 6: no input keeps the tank's floor, the dual
    method's step is infinite (INFEASIBLE), and the fallback gives the 5 kWh, then nothing (the 1 kWh left cannot
    meet the device's 5)."""
    sol = solve(one_tank([-3.0, -3.0], lo=-50, hi=-5, x0=6, cap=100), "active-set")
    assert sol.status.tolist() == [Status.INFEASIBLE]
    np.testing.assert_allclose(sol.u_kwh[0, :, 0], [-5.0, 0.0])


def test_hard_random_batches_agree_with_cvxpy() -> None:
    """43 batches of 4 problems of 1-12 hours, tanks of 0.2 kWh and up, empty, half full or full, requests up to 20x
    the usual: the active set ends at CVXPY's optimum on every one. Among them, a problem whose optimum a purely
    absolute stopping tolerance (1e-12 kWh) misses, and one that takes 65 steps (an iteration cap of 60 stops it)."""
    rng = np.random.default_rng(0)
    for _ in range(43):
        base = random_problems(rng, 4, int(rng.integers(1, 13)))
        cap = base.capacity_kwh * rng.choice([1.0, 0.05, 0.01, 0.002])
        x0 = rng.choice([0.0, 1.0, 0.5], size=cap.shape) * cap
        request = base.request_kwh * rng.choice([1, 5, 20])
        assert_agree(TrackingProblem(request, base.efficiency, base.u_low_kwh, base.u_high_kwh, x0, cap, base.decay,
                                     base.has_tank, base.eps))  # fmt: skip
