"""Multipliers of the constraints that the distributed method holds as bounds.

The LDA iterates multipliers only for the multi-actuator delay rows. A single-actuator row
and an energy row are folded into an actuator's box (u_j >= sqrt(coef / budget), |u_j| <=
radius_j), so their multipliers are read off at the end: an output resting on such a bound
and pushed against it by the Lagrangian gradient carries the bound multiplier, and it is
attributed to the constraint that makes the bound. Each actuator does this from what it
holds (its gradient, its bounds, its single rows), so the loop below runs per actuator; it
is compiled because, written as array operations, it costs more than the whole inner layer
of a small control step.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from wsancvx.problem import PrimalProblem
from wsancvx.typing import FloatArray, IntArray

#: Relative distance to a bound within which an output counts as resting on it.
ON_BOUND = 1e-9


@njit(cache=True)
def _recover(u: FloatArray, grad: FloatArray, lo: FloatArray, hi: FloatArray,
             u_min: FloatArray, u_max: FloatArray, radius: FloatArray, energy_weight: float,
             indptr: IntArray, cols: IntArray, values: FloatArray, budget: FloatArray,
             lam_energy: FloatArray, lam_delay: FloatArray) -> None:
    """Bound multipliers into ``lam_energy`` and the single rows of ``lam_delay``."""
    n_a = u.shape[0]
    at_lo = np.zeros(n_a, dtype=np.bool_)
    for j in range(n_a):
        width = max(1.0, hi[j] - lo[j])
        at_lo[j] = u[j] <= lo[j] + ON_BOUND * width and grad[j] > 0
        at_hi = u[j] >= hi[j] - ON_BOUND * width and grad[j] < 0
        if at_hi and radius[j] <= u_max[j] and u[j] > 0:  # the energy row makes hi
            lam_energy[j] = -grad[j] / (2.0 * energy_weight * u[j])
        elif at_lo[j] and -radius[j] >= u_min[j] and u[j] < 0:  # ... or lo
            lam_energy[j] = grad[j] / (-2.0 * energy_weight * u[j])
    # a single row whose implied bound is the actuator's lower bound; on ties the first
    # such row takes the multiplier
    for r in range(indptr.shape[0] - 1):
        if indptr[r + 1] - indptr[r] != 1:
            continue
        j, c = cols[indptr[r]], values[indptr[r]]
        if at_lo[j] and np.sqrt(c / budget[r]) >= lo[j] * (1 - 1e-12):
            lam_delay[r] = grad[j] / (2.0 * c / u[j] ** 3)
            at_lo[j] = False


def recover_multipliers(problem: PrimalProblem, u: FloatArray, lam_delay: FloatArray,
                        grad: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Energy multipliers, and the delay multipliers completed on the single rows.

    Parameters
    ----------
    problem
        The instance.
    u
        The outputs.
    lam_delay
        Multipliers of the delay rows in the original scaling, zero on single rows.
    grad
        ∇_u L at u with those multipliers and no bound multipliers, when the engine has it
        (each actuator computed it in its last bundle); evaluated here otherwise.
    """
    lam_delay = np.array(lam_delay, dtype=np.float64)
    lam_energy = np.zeros(problem.n_a)
    if grad is None:
        grad = problem.lagrangian_gradient(u, lam_energy, np.maximum(lam_delay, 0.0))
    lo, hi = problem.box
    indptr, cols, values, budget = problem.delay_csr
    _recover(np.asarray(u, dtype=np.float64), np.asarray(grad, dtype=np.float64), lo, hi,
             problem.u_min, problem.u_max, problem.energy_radius, problem.energy_weight,
             indptr, cols, values, budget, lam_energy, lam_delay)
    return lam_energy, lam_delay


@njit(cache=True)
def _run_multipliers(u: FloatArray, grad: FloatArray, lo: FloatArray, hi: FloatArray,
                     u_min: FloatArray, u_max: FloatArray, radius: FloatArray,
                     energy_weight: float, indptr: IntArray, cols: IntArray,
                     values: FloatArray, budget: FloatArray, rows: IntArray,
                     lam_hat: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(λ_E, λ_T, λ̂_T = λ_T (T_th - T_d)) from the normalised multipliers of ``rows``."""
    lam_delay = np.zeros(budget.shape[0])
    for a in range(rows.shape[0]):
        lam_delay[rows[a]] = lam_hat[a] / budget[rows[a]]
    lam_energy = np.zeros(u.shape[0])
    _recover(u, grad, lo, hi, u_min, u_max, radius, energy_weight, indptr, cols, values,
             budget, lam_energy, lam_delay)
    return lam_energy, lam_delay, lam_delay * budget


def run_multipliers(problem: PrimalProblem, u: FloatArray, grad: FloatArray | None,
                    rows: IntArray, lam_hat: FloatArray
                    ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`recover_multipliers` of a run of ``lda`` in one compiled call.

    Parameters
    ----------
    problem
        The instance.
    u, grad
        The outputs and ∇_u L at them without the bound multipliers (the run's; None:
        evaluated here).
    rows, lam_hat
        The multi-actuator rows and their normalised multipliers λ̂ = λ (T_th - T_d).

    Returns
    -------
    lam_energy, lam_delay, lam_hat_all
        The energy and delay multipliers (original scaling; the single rows recovered from
        the bounds), and every row's λ̂ (what the next step warm-starts from).
    """
    lo, hi = problem.box
    indptr, cols, values, budget = problem.delay_csr
    if grad is None:  # an engine that does not keep ∇_u L (the tests' NumPy oracle)
        lam_delay = np.zeros(len(budget))
        lam_delay[rows] = lam_hat / budget[rows]
        lam_energy, lam_delay = recover_multipliers(problem, u, lam_delay)
        return lam_energy, lam_delay, lam_delay * budget
    return _run_multipliers(u, grad, lo, hi, problem.u_min, problem.u_max,  # type: ignore[no-any-return]
                            problem.energy_radius, problem.energy_weight, indptr, cols,
                            values, budget, rows, lam_hat)
