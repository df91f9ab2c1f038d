"""The owners' block problems of ``admm``, compiled (Numba): one POI or one delay row each.

Each owner b holds, for every member j of its block, the point v_bj = û_j + y_bj and the
penalty ρ_bj, and solves its block problem exactly:

* POI p: min (c_p + Σ_j B_pj w_j)² + Σ_j ρ_j/2 (w_j - v_j)², in closed form: with
  s = c_p + B_p'w the optimal residual, s = (c_p + B_p'v) / (1 + 2 Σ_j B_pj² / ρ_j) and
  w_j = v_j - 2 s B_pj / ρ_j;
* delay row i: the projection min Σ_j ρ_j/2 (w_j - v_j)² subject to
  Σ_j coef_ij / w_j² <= budget_i and the members' boxes lo_j <= w_j <= hi_j (lo > 0). If
  w = clip(v) is feasible, μ = 0; otherwise the row's multiplier μ > 0 solves
  φ(μ) = Σ_j coef_ij / w_j(μ)² - budget_i = 0, where w_j(μ) is the root above max(v_j, 0) of
  ρ_j w³ (w - v_j) = 2 μ coef_ij (stationarity in w_j), clipped to the box; φ is
  decreasing, and μ is found by Newton's method safeguarded by a bracket, warm-started from
  the previous round's μ. Each w_j(μ) is a Newton iteration from the right of the root,
  where the quartic is convex and increasing (monotone convergence).

A block's multiplier at the fixed point is its gradient: 2 s for a POI, μ for a row (the
delay multiplier the certificate uses).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from wsancvx.typing import BoolArray, FloatArray, IntArray

#: Newton iterations: of one member's quartic, and of a row's multiplier.
QUARTIC_ITER = 100
MU_ITER = 200
#: Relative step at which both Newton iterations stop, and the relative row residual
#: |φ| / budget at which a row's multiplier is accepted.
REL_TOL = 1e-14


@njit(cache=True)
def _member(v: float, k: float, guess: float) -> tuple[float, float]:
    """The root w > max(v, 0) of w³ (w - v) = k (k > 0) and dw/dk, from ``guess`` when it
    lies right of the root (the previous round's root usually does, or nearly)."""
    w = guess
    if not (w > max(v, 0.0) and w * w * w * (w - v) >= k):
        w = max(v, 0.0) + k ** 0.25  # w³ (w - v) >= k here: right of the root
    for _ in range(QUARTIC_ITER):
        q = w * w * w * (w - v) - k
        dq = w * w * (4.0 * w - 3.0 * v)
        step = q / dq
        w -= step
        if abs(step) <= REL_TOL * w:
            break
    return w, 1.0 / (w * w * (4.0 * w - 3.0 * v))


@njit(cache=True)
def _row_at(mu: float, v: FloatArray, coef: FloatArray, rho: FloatArray, lo: FloatArray,
            hi: FloatArray, budget: float, w: FloatArray) -> tuple[float, float]:
    """w(μ) (written to ``w``, whose values are the starting guesses), φ(μ) and φ'(μ).

    A member's problem at fixed μ is convex on its box, so its solution is the clipped
    root (and does not move with μ where clipped)."""
    phi, dphi = -budget, 0.0
    for j in range(v.shape[0]):
        scale = 2.0 * coef[j] / rho[j]
        root, dwdk = _member(v[j], mu * scale, w[j])
        wj = min(max(root, lo[j]), hi[j])
        w[j] = wj
        phi += coef[j] / (wj * wj)
        if wj == root:
            dphi -= 2.0 * coef[j] / (wj * wj * wj) * dwdk * scale
    return phi, dphi


@njit(cache=True)
def project_row(v: FloatArray, coef: FloatArray, rho: FloatArray, lo: FloatArray,
                hi: FloatArray, budget: float, mu0: float, w: FloatArray) -> float:
    """The projection of v onto one delay row within the members' boxes [lo, hi] (lo > 0),
    written to ``w``; returns the row's multiplier."""
    n = v.shape[0]
    load = 0.0
    for j in range(n):
        w[j] = min(max(v[j], lo[j]), hi[j])
        load += coef[j] / (w[j] * w[j])
    if load <= budget:
        return 0.0
    # the load at the upper ends is the least the row can carry (PP's pre-check has made
    # sure that it meets the budget)
    low, high = 0.0, np.inf  # the bracket of μ
    mu = mu0 if mu0 > 0.0 else 1.0
    at_mu = False  # whether w holds w(μ)
    for _ in range(MU_ITER):
        phi, dphi = _row_at(mu, v, coef, rho, lo, hi, budget, w)
        at_mu = True
        if phi > 0.0:
            low = mu
        else:
            high = mu
        if abs(phi) <= REL_TOL * budget:
            break
        if mu > 1e250:
            break  # every member at its upper end and still over budget: nothing to gain
        step = mu - phi / dphi if dphi < 0.0 else np.inf  # every member clipped: bisect
        if high == np.inf:  # no upper end yet: Newton (φ convex-ish) or grow
            nxt = min(max(step, 2.0 * mu), 1e3 * mu)
        elif low < step < high:
            nxt = step
        else:
            nxt = 0.5 * (low + high)
        stop = abs(nxt - mu) <= REL_TOL * mu or (
            high < np.inf and high - low <= REL_TOL * high)
        mu, at_mu = nxt, False
        if stop:
            break
    if not at_mu:
        _row_at(mu, v, coef, rho, lo, hi, budget, w)
    return mu


@njit(cache=True)
def solve_blocks(n_poi: int, ptr: IntArray, coef: FloatArray, c: FloatArray,
                 budget: FloatArray, v: FloatArray, rho: FloatArray, lo: FloatArray,
                 hi: FloatArray, active: BoolArray, w: FloatArray, mu: FloatArray,
                 s_poi: FloatArray) -> None:
    """Every active block's problem (entries ``ptr[b]:ptr[b+1]`` of block b, in place)."""
    for b in range(ptr.shape[0] - 1):
        if not active[b]:
            continue
        a, e = ptr[b], ptr[b + 1]
        if b < n_poi:
            spread, total = 0.0, c[b]
            for t in range(a, e):
                spread += coef[t] * coef[t] / rho[t]
                total += coef[t] * v[t]
            s = total / (1.0 + 2.0 * spread)
            s_poi[b] = s
            for t in range(a, e):
                w[t] = v[t] - 2.0 * s * coef[t] / rho[t]
        else:
            r = b - n_poi
            mu[r] = project_row(v[a:e], coef[a:e], rho[a:e], lo[a:e], hi[a:e], budget[r],
                                mu[r], w[a:e])


__all__ = ["project_row", "solve_blocks"]
