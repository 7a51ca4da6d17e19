"""The tracking QP (Eq. (9)): microseconds per building-hour solve for each way of solving it, side by side.

    python benchmarks/bench_qp.py [--zone 1] [--hours 1000] [--reference-sample 300]

Instances are recorded from the simulator: every building of a zone, every hour of the period, with oracle
forecasts, true parameters, and requests from the paper's initial aggregator policy (a 25-tap moving average
over the predicted no-storage aggregate, apportioned in proportion to each building's positive no-storage
demand); the tanks' states come from following those requests. Each solver solves the same instances
(CVXPY and DAQP on a sample: they are slow); the script checks that they agree.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import numpy as np

from tclflex.control.qp import TrackingProblem, solve
from tclflex.data import load_zone
from tclflex.scheme.tracking import record_qp_instances
from tclflex.sim.evaluate import protocol_district


def subset(problem: TrackingProblem, idx: np.ndarray) -> TrackingProblem:
    return TrackingProblem(
        problem.request_kwh[idx],
        problem.efficiency[idx],
        problem.u_low_kwh[idx],
        problem.u_high_kwh[idx],
        problem.x0_kwh[idx],
        problem.capacity_kwh[idx],
        problem.decay[idx],
        problem.has_tank[idx],
        problem.eps,
    )


def daqp_solver() -> Callable[[TrackingProblem], np.ndarray] | None:
    """DAQP called directly (dense H, bounds as simple bounds, state bounds as general rows), if installed."""
    try:
        import daqp
    except ImportError:
        return None
    from tclflex.control.virtual_battery import state_matrix, state_offset

    def run(problem: TrackingProblem) -> np.ndarray:
        out = np.zeros((problem.n_problems, problem.horizon, 2))
        t = problem.horizon
        for p in range(problem.n_problems):
            tanks = [k for k in (0, 1) if problem.has_tank[p, k]]
            m = (1.0 / problem.efficiency[p][:, tanks]).reshape(-1)  # hour-major
            n = m.size
            kk = len(tanks)
            mm = np.zeros((t, n))
            for j in range(kk):
                mm[np.arange(t), np.arange(t) * kk + j] = m[j::kk]
            h = 2 * (mm.T @ mm + problem.eps * np.eye(n))
            f = -2 * mm.T @ problem.request_kwh[p]
            rows, up, low = [], [], []
            for j, k in enumerate(tanks):
                lam = np.zeros((t, n))
                lam[:, j::kk] = state_matrix(float(problem.decay[p, k]), t)
                off = state_offset(float(problem.decay[p, k]), t, float(problem.x0_kwh[p, k]))
                rows.append(lam)
                up.append(problem.capacity_kwh[p, k] - off)
                low.append(-off)
            a = np.vstack(rows)
            bupper = np.concatenate([problem.u_high_kwh[p][:, tanks].reshape(-1), *up])
            blower = np.concatenate([problem.u_low_kwh[p][:, tanks].reshape(-1), *low])
            x, _, _, _ = daqp.solve(h, f, a, bupper, blower, np.zeros(bupper.size, dtype=np.int32))
            out[p][:, tanks] = np.asarray(x).reshape(t, kk)
        return out

    return run


def per_problem_us(fn: Callable[[], object], n: int, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--zone", type=int, default=1)
    parser.add_argument("--start", type=int, default=4000, help="first hour (summer: cooling matters)")
    parser.add_argument("--hours", type=int, default=1000)
    parser.add_argument("--reference-sample", type=int, default=300)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    district, _ = protocol_district(load_zone(args.zone), "full-year")
    problems = record_qp_instances(district, slice(args.start, args.start + args.hours))
    n = problems.n_problems
    print(f"{n} instances recorded (zone {args.zone}, hours {args.start}..{args.start + args.hours - 1}, 9 buildings)")

    solve(subset(problems, np.arange(2)), "active-set")  # compile / load the cache
    fast_us = per_problem_us(lambda: solve(problems, "active-set"), n, 5)
    fast = solve(problems, "active-set")
    from tclflex.control import qp_active_set

    saved = qp_active_set.PARALLEL_MIN_PROBLEMS
    qp_active_set.PARALLEL_MIN_PROBLEMS = n + 1
    serial_us = per_problem_us(lambda: solve(problems, "active-set"), n, 5)
    qp_active_set.PARALLEL_MIN_PROBLEMS = saved
    print(f"active-set on one core: {serial_us:8.1f} us per building-hour")
    print(
        f"active-set (tclflex, batched over {os.cpu_count()} cores): {fast_us:8.1f} us per building-hour; "
        f"iterations mean {fast.iterations.mean():.1f}, max {fast.iterations.max()}; "
        f"status counts {np.bincount(fast.status).tolist()}"
    )

    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(n, size=min(args.reference_sample, n), replace=False))
    sample = subset(problems, idx)
    from tclflex.control import qp_cvxpy
    from tclflex.control.qp_cvxpy import ParametrisedCvxpy

    tight = dict(qp_cvxpy.CLARABEL_SETTINGS)
    qp_cvxpy.CLARABEL_SETTINGS.clear()  # Clarabel's default tolerances (what a plain CVXPY call uses)
    default_us = per_problem_us(lambda: solve(sample, "cvxpy"), sample.n_problems, 1)
    loose = solve(sample, "cvxpy")
    qp_cvxpy.CLARABEL_SETTINGS.update(tight)
    rebuilt_us = per_problem_us(lambda: solve(sample, "cvxpy"), sample.n_problems, 1)
    param = ParametrisedCvxpy()
    param(subset(sample, np.arange(5)))  # build the cached problems
    param_us = per_problem_us(lambda: param(sample), sample.n_problems, 1)
    reference = solve(sample, "cvxpy")
    rel = np.abs(fast.objective[idx] - reference.objective) / np.maximum(np.abs(reference.objective), 1e-12)
    du = np.abs(fast.u_kwh[idx] - reference.u_kwh).max()
    du_loose = np.abs(loose.u_kwh - reference.u_kwh).max()
    print(
        f"CVXPY rebuilt every hour, Clarabel defaults: {default_us:8.1f} us per building-hour "
        f"(max |u - tight| {du_loose:.1e} kWh)"
    )
    print(f"CVXPY rebuilt every hour (Clarabel, tolerances 1e-14): {rebuilt_us:8.1f} us per building-hour")
    print(f"CVXPY with parameters (Clarabel):    {param_us:8.1f} us per building-hour")
    daqp_run = daqp_solver()
    if daqp_run is not None:
        daqp_us = per_problem_us(lambda: daqp_run(sample), sample.n_problems, 1)
        du_daqp = np.abs(daqp_run(sample) - reference.u_kwh).max()
        print(
            f"DAQP called directly (dense):        {daqp_us:8.1f} us per building-hour (max |u - CVXPY| {du_daqp:.1e})"
        )
    print(
        f"speed-up of active-set: {default_us / fast_us:.0f}x CVXPY rebuilt (defaults), {rebuilt_us / fast_us:.0f}x "
        f"CVXPY rebuilt (tight), {param_us / fast_us:.0f}x CVXPY with "
        f"parameters (target: >= 250x rebuilt, <= 25 us)"
    )
    print(f"agreement with CVXPY on the sample: objective rel. diff max {rel.max():.1e}, max |u diff| {du:.1e} kWh")
    year = 4 * 9 * 8759
    print(f"a full year of all four zones ({year} solves) at this rate: {year * fast_us / 1e6:.1f} s in the QP")


if __name__ == "__main__":
    main()
