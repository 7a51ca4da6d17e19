"""The fast exact path for the tracking QP: a dual active-set method (Goldfarb & Idnani 1983), compiled.

The QP of :mod:`tclflex.control.qp` is strictly convex (eps > 0), small (n = T K <= 24 variables) and
structured, which this solver uses:

* variables ordered hour-major, i = l K + k, so the Hessian G = 2 (M^T M + eps I) is block diagonal with
  K x K blocks, one per hour; its Cholesky factor and the initial basis J = L^{-T} are written in closed form,
  and so is the unconstrained minimum;
* the 4 n constraints are never stored: a bound on u_{l,k} has a unit normal, a bound on the state x_{l+1,k}
  has the normal a_k^{l-j} on u_{j,k}, j <= l; all slacks come from one pass of Eq. (5).

The method keeps J^T N = [R; 0] for the active normals N (J = L^{-T} Q), adds the most violated constraint,
takes full or partial steps in the primal and dual, and drops constraints with Givens rotations (the classic
dual method as in quadprog). It ends in a finite number of steps at the exact optimum, or proves the
problem infeasible. Each problem of a batch is solved on its own, in one compiled loop.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable

import numba
import numpy as np
from numpy.typing import NDArray

from tclflex.control.problem import Status, TrackingProblem, TrackingSolution
from tclflex.core.types import FloatArray

_OPTIMAL = int(Status.OPTIMAL)
_INFEASIBLE = int(Status.INFEASIBLE)
_INVALID = int(Status.INVALID_INPUT)
_MAX_ITER = int(Status.MAX_ITERATIONS)


@numba.njit(cache=True, inline="always")
def _normal(cid: int, n_tank: int, decay: FloatArray, out: FloatArray) -> None:
    """Dense normal vector of constraint ``cid`` (c . u >= b), written into ``out``."""
    out[:] = 0.0
    i, kind = divmod(cid, 4)
    if kind == 0:
        out[i] = 1.0
    elif kind == 1:
        out[i] = -1.0
    else:
        hour, k = divmod(i, n_tank)
        sign = 1.0 if kind == 2 else -1.0
        coef = sign
        for j in range(hour, -1, -1):
            out[j * n_tank + k] = coef
            coef *= decay[k]


@numba.njit(cache=True)
def _slacks(
    u: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    x0: FloatArray,
    cap: FloatArray,
    decay: FloatArray,
    n_tank: int,
    out: FloatArray,
) -> None:
    """Slack c . u - b of every constraint (negative when violated)."""
    n_hour = u.shape[0] // n_tank
    for k in range(n_tank):
        state = x0[k]
        for hour in range(n_hour):
            i = hour * n_tank + k
            state = decay[k] * state + u[i]
            out[4 * i] = u[i] - lo[i]
            out[4 * i + 1] = hi[i] - u[i]
            out[4 * i + 2] = state
            out[4 * i + 3] = cap[k] - state


@numba.njit(cache=True)
def _solve_one(
    request: FloatArray,  # (T,)
    inv_eff: FloatArray,  # (T * K,) 1 / eta, hour-major
    lo: FloatArray,  # (T * K,)
    hi: FloatArray,  # (T * K,)
    x0: FloatArray,  # (K,)
    cap: FloatArray,  # (K,)
    decay: FloatArray,  # (K,)
    eps: float,
    u: FloatArray,  # (T * K,) out
    max_iter: int,
) -> tuple[int, int]:
    n = u.shape[0]
    n_tank = x0.shape[0]
    n_hour = n // n_tank
    n_con = 4 * n
    jac = np.zeros((n, n))  # J
    # -- closed-form Cholesky of the 1x1 or 2x2 hourly blocks, J = L^{-T}, unconstrained minimum (Eq. (9))
    for hour in range(n_hour):
        if n_tank == 1:
            g = 2.0 * (inv_eff[hour] ** 2 + eps)
            jac[hour, hour] = 1.0 / math.sqrt(g)
            u[hour] = 2.0 * request[hour] * inv_eff[hour] / g
        else:
            i = 2 * hour
            m1 = inv_eff[i]
            m2 = inv_eff[i + 1]
            g11 = 2.0 * (m1 * m1 + eps)
            g12 = 2.0 * m1 * m2
            g22 = 2.0 * (m2 * m2 + eps)
            det = 4.0 * eps * (m1 * m1 + m2 * m2 + eps)  # g11 g22 - g12^2 without cancellation
            l11 = math.sqrt(g11)
            l21 = g12 / l11
            l22 = math.sqrt(det / g11)
            jac[i, i] = 1.0 / l11
            jac[i, i + 1] = -l21 / (l11 * l22)
            jac[i + 1, i + 1] = 1.0 / l22
            b1 = 2.0 * request[hour] * m1
            b2 = 2.0 * request[hour] * m2
            u[i] = (g22 * b1 - g12 * b2) / det
            u[i + 1] = (g11 * b2 - g12 * b1) / det
    scale = 1.0
    for i in range(n):
        scale = max(scale, abs(lo[i]), abs(hi[i]))
    for k in range(n_tank):
        scale = max(scale, cap[k])
    tol = 1e-12 * scale
    r_mat = np.zeros((n, n))
    active = np.zeros(n, dtype=np.int64)
    dual = np.zeros(n)
    is_active = np.zeros(n_con, dtype=np.bool_)
    slack = np.zeros(n_con)
    normal = np.zeros(n)
    d = np.zeros(n)
    z = np.zeros(n)
    r = np.zeros(n)
    nz = np.zeros(n, dtype=np.int64)
    q = 0
    iterations = 0
    while True:
        _slacks(u, lo, hi, x0, cap, decay, n_tank, slack)
        p = -1
        worst = -tol
        for c in range(n_con):
            if not is_active[c] and slack[c] < worst:
                worst = slack[c]
                p = c
        if p < 0:
            return _OPTIMAL, iterations
        slack_p = slack[p]
        _normal(p, n_tank, decay, normal)
        nnz = 0
        for i in range(n):
            if normal[i] != 0.0:
                nz[nnz] = i
                nnz += 1
        dual_p = 0.0
        while True:
            iterations += 1
            if iterations > max_iter:
                return _MAX_ITER, iterations
            # d = J^T n_p; z = J[:, q:] d[q:]; r = R^{-1} d[:q]
            for c in range(n):
                acc = 0.0
                for j in range(nnz):
                    acc += jac[nz[j], c] * normal[nz[j]]
                d[c] = acc
            d2 = 0.0
            dn = 0.0
            for c in range(n):
                dn += d[c] * d[c]
                if c >= q:
                    d2 += d[c] * d[c]
            for i in range(n):
                acc = 0.0
                for c in range(q, n):
                    acc += jac[i, c] * d[c]
                z[i] = acc
            for j in range(q - 1, -1, -1):
                acc = d[j]
                for c in range(j + 1, q):
                    acc -= r_mat[j, c] * r[c]
                r[j] = acc / r_mat[j, j]
            # partial step (keeps the duals of the active set non-negative)
            t1 = math.inf
            drop = -1
            for j in range(q):
                if r[j] > 1e-14 * (1.0 + abs(dual[j])):
                    ratio = dual[j] / r[j]
                    if ratio < t1:
                        t1 = ratio
                        drop = j
            # full step (makes constraint p active)
            t2 = math.inf
            if d2 > 1e-24 * dn:
                t2 = -slack_p / d2  # z . n_p = ||d[q:]||^2
            t = min(t1, t2)
            if t == math.inf:
                return _INFEASIBLE, iterations
            if t2 < math.inf:
                for i in range(n):
                    u[i] += t * z[i]
            for j in range(q):
                dual[j] -= t * r[j]
            dual_p += t
            if t2 <= t1:
                # add p: rotate d[q+1:] into d[q], applying the same rotations to J's columns
                for c in range(n - 1, q, -1):
                    a_ = d[c - 1]
                    b_ = d[c]
                    if b_ == 0.0:
                        continue
                    h = math.hypot(a_, b_)
                    cs = a_ / h
                    sn = b_ / h
                    d[c - 1] = h
                    d[c] = 0.0
                    for i in range(n):
                        ja = jac[i, c - 1]
                        jb = jac[i, c]
                        jac[i, c - 1] = cs * ja + sn * jb
                        jac[i, c] = -sn * ja + cs * jb
                for j in range(q + 1):
                    r_mat[j, q] = d[j]
                active[q] = p
                dual[q] = dual_p
                is_active[p] = True
                q += 1
                break
            # drop the active constraint that blocks the step, then retriangularise R (Givens on rows)
            is_active[active[drop]] = False
            for c in range(drop, q - 1):
                active[c] = active[c + 1]
                dual[c] = dual[c + 1]
                for j in range(n):
                    r_mat[j, c] = r_mat[j, c + 1]
            for j in range(n):
                r_mat[j, q - 1] = 0.0
            q -= 1
            for c in range(drop, q):
                a_ = r_mat[c, c]
                b_ = r_mat[c + 1, c]
                if b_ == 0.0:
                    continue
                h = math.hypot(a_, b_)
                cs = a_ / h
                sn = b_ / h
                for col in range(c, q):
                    ra = r_mat[c, col]
                    rb = r_mat[c + 1, col]
                    r_mat[c, col] = cs * ra + sn * rb
                    r_mat[c + 1, col] = -sn * ra + cs * rb
                r_mat[c + 1, c] = 0.0
                for i in range(n):
                    ja = jac[i, c]
                    jb = jac[i, c + 1]
                    jac[i, c] = cs * ja + sn * jb
                    jac[i, c + 1] = -sn * ja + cs * jb
            # the step changed u: recompute the slack of p
            acc = 0.0
            for i in range(n):
                acc += normal[i] * u[i]
            i_p, kind = divmod(p, 4)
            if kind == 0:
                slack_p = acc - lo[i_p]
            elif kind == 1:
                slack_p = acc + hi[i_p]
            else:
                hour, k = divmod(i_p, n_tank)
                offset = decay[k] ** (hour + 1) * x0[k]
                slack_p = acc + offset if kind == 2 else acc - offset + cap[k]


@numba.njit(cache=True)
def _fallback(lo: FloatArray, hi: FloatArray, x0: float, cap: float, decay: float, out: FloatArray) -> None:
    """Hour by hour, the input nearest 0 within that hour's bounds (NaN bounds ignored), tank bounds first."""
    state = x0 if math.isfinite(x0) else 0.0
    for h in range(out.shape[0]):
        kept = decay * state if math.isfinite(decay) else state
        s_lo = -kept
        s_hi = (cap - kept) if math.isfinite(cap) else math.inf
        lower = max(lo[h], s_lo) if math.isfinite(lo[h]) else s_lo
        upper = min(hi[h], s_hi) if math.isfinite(hi[h]) else s_hi
        if lower > upper:  # the model contradicts itself: keep the tank's own bounds
            lower, upper = s_lo, s_hi
        v = min(max(0.0, lower), upper)
        out[h] = v
        state = kept + v


def _solve_batch_impl(
    request: FloatArray,  # (P, T)
    efficiency: FloatArray,  # (P, T, 2)
    lo: FloatArray,  # (P, T, 2)
    hi: FloatArray,  # (P, T, 2)
    x0: FloatArray,  # (P, 2)
    cap: FloatArray,  # (P, 2)
    decay: FloatArray,  # (P, 2)
    has_tank: NDArray[np.bool_],  # (P, 2)
    eps: float,
    u_out: FloatArray,  # (P, T, 2)
    status: NDArray[np.int64],  # (P,)
    iterations: NDArray[np.int64],  # (P,)
) -> None:
    n_prob, n_hour = request.shape
    for p in numba.prange(n_prob):
        tanks = np.empty(2, dtype=np.int64)
        n_tank = 0
        for k in range(2):
            if has_tank[p, k]:
                tanks[n_tank] = k
                n_tank += 1
        u_out[p] = 0.0
        if n_tank == 0:
            status[p] = _OPTIMAL
            continue
        n = n_hour * n_tank
        inv_eff = np.empty(n)
        lo_c = np.empty(n)
        hi_c = np.empty(n)
        x0_c = np.empty(n_tank)
        cap_c = np.empty(n_tank)
        dec_c = np.empty(n_tank)
        valid = True
        for j in range(n_tank):
            k = tanks[j]
            x0_c[j] = x0[p, k]
            cap_c[j] = cap[p, k]
            dec_c[j] = decay[p, k]
            if not (math.isfinite(x0_c[j]) and math.isfinite(cap_c[j]) and cap_c[j] > 0.0):
                valid = False
            if not (math.isfinite(dec_c[j]) and 0.0 < dec_c[j] <= 1.0):
                valid = False
            for h in range(n_hour):
                i = h * n_tank + j
                eff = efficiency[p, h, k]
                inv_eff[i] = 1.0 / eff if eff > 0.0 else math.nan
                lo_c[i] = lo[p, h, k]
                hi_c[i] = hi[p, h, k]
                if not (math.isfinite(inv_eff[i]) and math.isfinite(lo_c[i]) and math.isfinite(hi_c[i])):
                    valid = False
        for h in range(n_hour):
            if not math.isfinite(request[p, h]):
                valid = False
        code = _INVALID
        u = np.zeros(n)
        if valid:
            bounds_ok = True
            for i in range(n):
                if lo_c[i] > hi_c[i]:
                    bounds_ok = False
            code = _INFEASIBLE
            if bounds_ok:
                code, iters = _solve_one(request[p], inv_eff, lo_c, hi_c, x0_c, cap_c, dec_c, eps, u, 10 * n + 50)
                iterations[p] = iters
        status[p] = code
        if code == _OPTIMAL:
            for j in range(n_tank):
                for h in range(n_hour):
                    u_out[p, h, tanks[j]] = u[h * n_tank + j]
        else:
            col = np.empty(n_hour)
            for j in range(n_tank):
                k = tanks[j]
                _fallback(lo[p, :, k].copy(), hi[p, :, k].copy(), x0[p, k], cap[p, k], decay[p, k], col)
                for h in range(n_hour):
                    u_out[p, h, k] = col[h]


def _renamed(func: Callable[..., None], name: str) -> Callable[..., None]:
    """A copy of ``func`` under another name, so that numba caches its two compilations apart."""
    copy = types.FunctionType(func.__code__, func.__globals__, name, func.__defaults__, func.__closure__)
    copy.__qualname__ = name
    return copy


_solve_batch = numba.njit(cache=True)(_renamed(_solve_batch_impl, "_solve_batch_serial"))
_solve_batch_parallel = numba.njit(cache=True, parallel=True)(_renamed(_solve_batch_impl, "_solve_batch_parallel"))
#: Batches at least this large are spread over the CPU's cores.
PARALLEL_MIN_PROBLEMS = 64


def solve_active_set(problem: TrackingProblem) -> TrackingSolution:
    """Solve every QP of the batch exactly (see the module docstring)."""
    n_prob, n_hour = problem.n_problems, problem.horizon
    u = np.zeros((n_prob, n_hour, 2))
    status = np.zeros(n_prob, dtype=np.int64)
    iterations = np.zeros(n_prob, dtype=np.int64)

    def f64(a: object) -> FloatArray:
        return np.ascontiguousarray(a, dtype=np.float64)

    kernel = _solve_batch_parallel if n_prob >= PARALLEL_MIN_PROBLEMS else _solve_batch
    kernel(
        f64(problem.request_kwh),
        f64(problem.efficiency),
        f64(problem.u_low_kwh),
        f64(problem.u_high_kwh),
        f64(problem.x0_kwh),
        f64(problem.capacity_kwh),
        f64(problem.decay),
        np.ascontiguousarray(problem.has_tank, dtype=np.bool_),
        float(problem.eps),
        u,
        status,
        iterations,
    )
    return TrackingSolution(u, status, problem.objective(u), iterations)
