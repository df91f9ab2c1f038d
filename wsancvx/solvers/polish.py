"""Active-set Newton polish of an approximate KKT point.

Interior-point solvers stop at a tolerance: Clarabel's objective agrees with Ipopt to about
1e-8 relative on the paper's instances, but because J is flat near the optimum its u is off
by about 1e-3. Given the active set that the approximate solution reveals, the KKT
conditions are a square nonlinear system

    ∇_u J(u) + Σ_{i in active} λ_i ∇g_i(u) = 0   on the free outputs,
    g_i(u) = 0                                  on the active rows,
    u_j = bound_j                               on the active bounds,

which Newton's method solves to machine precision in a few steps. The polished point is
kept only if its multipliers have the right signs and every inactive row still holds.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse.linalg import MatrixRankWarning, spsolve

from wsancvx.problem import PrimalProblem
from wsancvx.typing import FloatArray


@dataclass(frozen=True)
class Polished:
    """A polished KKT point."""

    u: FloatArray
    lam_energy: FloatArray
    lam_delay: FloatArray
    newton_steps: int
    residual: float


def bound_widths(problem: PrimalProblem) -> FloatArray:
    """Each output's bound scale: u_max - u_min, or the bounds' magnitude on a point box."""
    width = problem.u_max - problem.u_min
    magnitude = np.maximum(np.abs(problem.u_min), np.abs(problem.u_max))
    return np.where(width > 0, width, np.where(magnitude > 0, magnitude, 1.0))


def empty_batteries(problem: PrimalProblem) -> NDArray[np.bool_]:
    """Actuators whose energy radius is negligible against their box: held at 0 by the
    bound, their energy row's gradient vanishes there (no multiplier exists for it)."""
    return problem.energy_radius <= 1e-9 * bound_widths(problem)


def gradient_scale(problem: PrimalProblem, u: FloatArray) -> float:
    """max |∂J/∂u_j| at u (1 where the gradient is 0): the scale of stationarity."""
    largest = float(np.max(np.abs(problem.gradient(u)), initial=0.0))
    return largest if largest > 0 else 1.0


def _residual_weights(problem: PrimalProblem, u: FloatArray, free: NDArray[np.int64],
                      act_e: NDArray[np.int64], act_t: NDArray[np.int64]) -> FloatArray:
    """1 / scale of each KKT residual: the gradient's, E_res_j, each row's budget."""
    parts = [np.full(len(free), 1.0 / gradient_scale(problem, u)),
             1.0 / np.maximum(problem.E_res[act_e], 1e-300)]
    if len(act_t):
        assert problem.delay is not None
        parts.append(1.0 / problem.delay.budget[act_t])
    return np.concatenate(parts)


def _active_sets(
    problem: PrimalProblem, u: FloatArray, lam_e: FloatArray, lam_t: FloatArray, tol: float,
    multipliers_only: bool = False,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.bool_]]:
    """Rows and bounds taken as active: by multiplier or by a (near-)zero slack; with
    ``multipliers_only`` the weakly active rows (zero slack, zero multiplier), which make
    the KKT matrix singular when they outnumber a subsystem's free outputs, are left out."""
    width = bound_widths(problem)
    # Interior-point solvers stop short of a bound: near it (1e-3 of the range) and pushed
    # towards it by the Lagrangian's gradient, the bound is taken as active.
    with np.errstate(all="ignore"):  # delay terms are infinite at u_j <= 0
        push = problem.lagrangian_gradient(u, lam_e, lam_t)
    push = np.where(np.isfinite(push), push, problem.gradient(u))
    near = 1e-3 * width
    at_lo = (u <= problem.u_min + tol * width) | ((u <= problem.u_min + near) & (push > 0))
    at_hi = (u >= problem.u_max - tol * width) | ((u >= problem.u_max - near) & (push < 0))
    # An actuator with (almost) no energy left is held at 0 by its bound, not by its energy
    # row, whose gradient vanishes there (no multiplier exists for it).
    empty = empty_batteries(problem)
    at_lo |= empty & (problem.u_min == 0)
    at_hi |= empty & (problem.u_max == 0)
    # Relative to the residual energy itself: a nearly empty battery (1e-4 J) still binds.
    g_e = problem.energy_values(u) / np.maximum(problem.E_res, 1e-300)
    lam_scale = max(1e-300, float(np.max(np.abs(np.concatenate([lam_e, lam_t, [0.0]])))))
    slack_tol = np.inf if multipliers_only else -tol  # inf: no row is active by slack alone
    # By multiplier: the (relative) multiplier must also dominate the (relative) slack, as
    # at an interior-point iterate λ_i (-g_i) ≈ μ makes both small for inactive rows.
    energy = np.flatnonzero(((lam_e > np.maximum(tol, -g_e) * lam_scale) | (g_e > slack_tol))
                            & ~empty)
    delay = np.zeros(0, dtype=np.int64)
    if problem.delay is not None and problem.delay.m:
        g_t = problem.delay_values(u) / problem.delay.budget
        delay = np.flatnonzero((lam_t > np.maximum(tol, -g_t) * lam_scale) | (g_t > slack_tol))
    # An output held by an active energy row is not also held by a bound, and an output in
    # an active delay row cannot sit on a bound at or below 0 (its delay term would be
    # infinite): a tiny η_j makes its implied lower bound tiny, not zero.
    held = np.zeros(problem.n_a, dtype=bool)
    held[energy] = True
    in_delay = np.zeros(problem.n_a, dtype=bool)
    in_delay[_delay_actuators(problem, delay)] = True
    at_lo &= ~(in_delay & (problem.u_min <= 0))
    return energy, delay, at_lo & ~held, at_hi & ~held


def polish(
    problem: PrimalProblem,
    u: FloatArray,
    lam_energy: FloatArray,
    lam_delay: FloatArray,
    tol: float = 1e-6,
    max_steps: int = 20,
    max_rounds: int = 4,
) -> Polished | None:
    """Refine (u, λ) by Newton's method on the KKT system of the detected active set.

    A row whose multiplier comes out negative leaves the active set and the Newton solve
    is repeated from the solver's point (at most ``max_rounds`` times). Returns ``None``
    when Newton fails or the result violates a sign or an inactive row.
    """
    u_in = np.asarray(u, dtype=np.float64)
    lam_e_in = np.maximum(np.asarray(lam_energy, dtype=np.float64), 0.0)
    lam_t_in = np.maximum(np.asarray(lam_delay, dtype=np.float64), 0.0)
    for multipliers_only in (False, True):
        sets = _active_sets(problem, u_in, lam_e_in, lam_t_in, tol, multipliers_only)
        point = _active_set_newton(problem, u_in, lam_e_in, lam_t_in, sets, max_steps,
                                   max_rounds)
        if point is not None:
            return point
    return None


def _active_set_newton(
    problem: PrimalProblem,
    u_in: FloatArray,
    lam_e_in: FloatArray,
    lam_t_in: FloatArray,
    sets: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.bool_]],
    max_steps: int,
    max_rounds: int,
) -> Polished | None:
    """Newton on an active set, corrected until signs and bounds are consistent."""
    act_e, act_t, at_lo, at_hi = sets
    for _ in range(max_rounds):
        solved = _newton(problem, u_in, act_e, act_t, at_lo, at_hi, lam_e_in, lam_t_in,
                         max_steps)
        if solved is None:
            return None
        point, free = solved
        negative_e = point.lam_energy[act_e] < 0
        negative_t = point.lam_delay[act_t] < 0
        below = point.u < problem.u_min
        above = point.u > problem.u_max
        if problem.delay is not None and problem.delay.m:
            # An output with a delay term cannot rest on a zero bound: the row it leaves
            # violated joins the active set instead (below).
            in_rows = np.asarray((problem.delay.coef_csr != 0).sum(axis=0)).ravel() > 0
            below &= ~(in_rows & (problem.u_min <= 0))
        grad = problem.lagrangian_gradient(point.u, point.lam_energy, point.lam_delay)
        scale = 1e-9 * gradient_scale(problem, point.u)
        held = empty_batteries(problem)  # no energy
        release_lo = at_lo & (grad < -scale) & ~held  # the gradient pulls it off its bound
        release_hi = at_hi & (grad > scale) & ~held
        violated_t = np.setdiff1d(
            np.flatnonzero(problem.delay_values(point.u) > 1e-12 * problem.delay.budget),
            act_t) if problem.delay is not None and problem.delay.m \
            else np.zeros(0, dtype=np.int64)
        changes = (negative_e.any() or negative_t.any() or below.any() or above.any()
                   or release_lo.any() or release_hi.any() or len(violated_t) > 0)
        if not changes:
            return point if _admissible(problem, point.u, point.lam_energy,
                                        point.lam_delay, free) else None
        # Rows with negative multipliers leave, outputs pushed past a bound join it, and
        # bounds whose multiplier would be negative are released.
        act_e = act_e[~negative_e]
        act_t = np.union1d(act_t[~negative_t], violated_t).astype(np.int64)
        at_lo = (at_lo & ~release_lo) | below
        at_hi = (at_hi & ~release_hi) | above
    return None


def _newton(
    problem: PrimalProblem,
    u_in: FloatArray,
    act_e: NDArray[np.int64],
    act_t: NDArray[np.int64],
    at_lo: NDArray[np.bool_],
    at_hi: NDArray[np.bool_],
    lam_e_in: FloatArray,
    lam_t_in: FloatArray,
    max_steps: int,
) -> tuple[Polished, NDArray[np.int64]] | None:
    """Newton's method on the KKT system of one active set."""
    u = u_in.copy()
    u[at_lo] = problem.u_min[at_lo]
    u[at_hi] = problem.u_max[at_hi]
    free = np.flatnonzero(~(at_lo | at_hi))
    if np.any(u[_delay_actuators(problem, act_t)] <= 0):
        return None
    lam_e = lam_e_in[act_e].copy()
    lam_t = lam_t_in[act_t].copy()
    residual = previous = np.inf
    weights = _residual_weights(problem, u, free, act_e, act_t)
    for step in range(1, max_steps + 1):
        with np.errstate(over="ignore"):  # tiny outputs only occur on rows to be rejected
            F, K = _kkt(problem, u, free, act_e, act_t, lam_e, lam_t)
        residual = float(np.max(np.abs(F * weights), initial=0.0))
        # Converged, or stalled at rounding level once already accurate (each part of the
        # residual relative to its own scale: the gradient's, E_res_j, the budget).
        if residual <= 1e-14 or (residual >= previous and residual <= 1e-10):
            full_e = np.zeros(problem.n_a)
            full_e[act_e] = lam_e
            full_t = np.zeros(problem.m_delay)
            full_t[act_t] = lam_t
            return Polished(u, full_e, full_t, step, residual), free
        previous = residual
        delta = _newton_step(K, F)
        if delta is None:
            return None  # a degenerate active set: keep the solver's point
        u[free] += delta[: len(free)]
        lam_e += delta[len(free): len(free) + len(act_e)]
        lam_t += delta[len(free) + len(act_e):]
    return None


def _delay_actuators(problem: PrimalProblem, rows: NDArray[np.int64]) -> NDArray[np.int64]:
    if problem.delay is None or len(rows) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(problem.delay.coef_csr[rows].indices).astype(np.int64)


#: Below this many outputs dense linear algebra beats scipy.sparse's per-call overhead.
DENSE_LIMIT = 300


def _kkt(
    problem: PrimalProblem,
    u: FloatArray,
    free: NDArray[np.int64],
    act_e: NDArray[np.int64],
    act_t: NDArray[np.int64],
    lam_e: FloatArray,
    lam_t: FloatArray,
) -> tuple[FloatArray, FloatArray | sparse.spmatrix]:
    """Residual and Jacobian of the reduced KKT system (dense when small)."""
    dense = problem.n_a <= DENSE_LIMIT
    ew = problem.energy_weight
    safe_u = np.where(u > 0, u, 1.0)  # columns with u <= 0 carry no delay term here
    hess_diag = np.zeros(problem.n_a)
    np.add.at(hess_diag, act_e, 2.0 * ew * lam_e)
    energy_jac = sparse.csr_matrix(
        (2.0 * ew * u[act_e], (np.arange(len(act_e)), act_e)), shape=(len(act_e), problem.n_a)
    )
    jac: FloatArray | sparse.spmatrix = energy_jac.toarray() if dense else energy_jac
    residual_rows = [problem.energy_values(u)[act_e]]
    if len(act_t):
        assert problem.delay is not None
        coef: Any = (problem.delay.coef[act_t].toarray() if dense
                     else problem.delay.coef_csr[act_t])
        delay_jac = coef * (-2.0 / safe_u**3) if dense else coef.multiply(-2.0 / safe_u**3)
        hess_diag += np.asarray((coef * (6.0 / safe_u**4) if dense
                                 else coef.multiply(6.0 / safe_u**4)).T @ lam_t).ravel()
        residual_rows.append(problem.delay_values(u)[act_t])
        jac = np.vstack([jac, delay_jac]) if dense else sparse.vstack([jac, delay_jac]).tocsr()
    stationarity = problem.gradient(u) + jac.T @ np.concatenate([lam_e, lam_t])
    F = np.concatenate([stationarity[free], *residual_rows])
    G = jac[:, free]
    if dense:
        H = (problem.objective_hessian + np.diag(hess_diag))[np.ix_(free, free)]
        zeros = np.zeros((G.shape[0], G.shape[0]))
        return F, np.block([[H, G.T], [G, zeros]])
    H = (problem.objective_hessian_sparse + sparse.diags(hess_diag)).tocsr()[free][:, free]
    return F, sparse.bmat([[H, G.T], [G, None]], format="csc")


#: Up to this many unknowns a singular KKT matrix gets a least-squares step.
LSTSQ_LIMIT = 2000


def _newton_step(K: FloatArray | sparse.spmatrix, F: FloatArray) -> FloatArray | None:
    """Solve K δ = -F; on a singular K (a degenerate active set: weakly active rows that
    outnumber a subsystem's free outputs, or dependent row gradients) the least-squares
    step of smallest norm, which still solves the consistent part; ``None`` when even that
    is unavailable (too large) or not finite."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", MatrixRankWarning)
        try:
            if isinstance(K, np.ndarray):
                delta = np.linalg.solve(K, -F)
            else:
                delta = np.asarray(spsolve(K, -F))
        except (RuntimeError, MatrixRankWarning, np.linalg.LinAlgError):
            if K.shape[0] > LSTSQ_LIMIT:
                return None
            dense = K if isinstance(K, np.ndarray) else K.toarray()
            delta = np.linalg.lstsq(dense, -F, rcond=None)[0]
    return np.asarray(delta, dtype=np.float64) if np.all(np.isfinite(delta)) else None


def _admissible(
    problem: PrimalProblem,
    u: FloatArray,
    lam_e: FloatArray,
    lam_t: FloatArray,
    free: NDArray[np.int64],
) -> bool:
    """Signs of multipliers (rows and bounds) and feasibility of the polished point."""
    if np.any(lam_e < 0) or np.any(lam_t < 0):
        return False
    held = empty_batteries(problem)
    if problem.max_violation(u) > 1e-10:
        return False
    grad = problem.lagrangian_gradient(u, lam_e, lam_t)
    scale = gradient_scale(problem, u)
    bound = np.setdiff1d(np.arange(problem.n_a), np.union1d(free, np.flatnonzero(held)))
    width = bound_widths(problem)[bound]
    at_lo = bound[np.abs(u[bound] - problem.u_min[bound]) <= 1e-12 * width]
    at_hi = bound[np.abs(u[bound] - problem.u_max[bound]) <= 1e-12 * width]
    # At a lower bound the gradient must push down (μ_lo = grad >= 0); at an upper bound up.
    return bool(np.all(grad[at_lo] >= -1e-9 * scale) and np.all(grad[at_hi] <= 1e-9 * scale))
