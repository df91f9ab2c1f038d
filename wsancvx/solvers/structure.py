"""What a compiled back-end depends on: delay-term slots, a digest of them, and the scaling.

Back-ends that build a model once per structure (CVXPY -> Clarabel, CasADi -> Ipopt, SUMT)
give every (POI, actuator) pair on the support of B a slot when the instance's delay rows
fit it, so that one model serves every event set on a topology; otherwise the slots are the
instance's own rows.

Every back-end scales an instance the same way (:class:`Scaling`), so that the solvers'
absolute tolerances mean relative ones whatever the units:

- variables: u = d ∘ ũ with d_j the magnitude of actuator j's box (bounds ∩ energy row), so
  ũ lies in [-1, 1];
- objective: s J with s = 1 / Ĵ, Ĵ the objective at a cheap feasible point (the better of
  the box's lower corner and the projected unconstrained minimiser, each pulled towards u_cap
  until every delay row holds). Ĵ >= J*, and it is not floored at 1: an instance with
  J* = 1e-4 is scaled up, not left at 1e-4 where an absolute tolerance of 1e-9 is loose;
- rows: each delay row divided by its budget T_th - T_d, the energy rows merged into the box.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse.linalg import spsolve

from wsancvx.problem import PrimalProblem
from wsancvx.typing import FloatArray, IntArray


@dataclass(frozen=True)
class DelaySlots:
    """Delay-term slots: the (row, actuator) pairs a built model has room for.

    Attributes
    ----------
    rows, cols
        Slot row and actuator of each pair.
    n_rows
        Number of slot rows.
    by_poi
        True when slot rows are POIs on the support of B, so that one model serves every
        event set on a topology (rows without an event get zero coefficients); False when
        the slots are the instance's own rows.
    """

    rows: IntArray
    cols: IntArray
    n_rows: int
    by_poi: bool

    @property
    def nnz(self) -> int:
        """Number of slots."""
        return len(self.rows)

    def row_of(self, problem: PrimalProblem) -> IntArray:
        """Slot row of each delay row of ``problem``."""
        if problem.delay is None:
            return np.zeros(0, dtype=np.int64)
        return problem.delay.poi if self.by_poi else np.arange(problem.delay.m)

    def load(self, problem: PrimalProblem) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """(q, budget, used): q = coef / budget per slot, each slot row's budget, used rows."""
        q = np.zeros(self.nnz)
        budget = np.ones(self.n_rows)
        used = np.zeros(self.n_rows, dtype=bool)
        if problem.delay is not None and problem.delay.m:
            delay = problem.delay
            row_of = self.row_of(problem)
            _, cols, values = delay.entries
            # slots and entries are both in row-major order: match them by linear key
            slot_keys = self.rows * problem.n_a + self.cols
            keys = row_of[delay.entry_rows] * problem.n_a + cols
            where = np.searchsorted(slot_keys, keys)
            assert np.array_equal(slot_keys[np.minimum(where, self.nnz - 1)], keys), \
                "every delay entry has a slot"
            q[where] = values / delay.budget[delay.entry_rows]
            budget[row_of] = delay.budget
            used[row_of] = True
        return q, budget, used


def delay_slots(problem: PrimalProblem) -> DelaySlots:
    """Slots on the support of B (rows = POIs) when the delay rows fit it, else the rows' own."""
    B = problem.B
    rows = np.repeat(np.arange(problem.n_p, dtype=np.int64), np.diff(B.indptr))
    cols = B.indices.astype(np.int64)
    delay = problem.delay
    if delay is not None:
        pois = delay.poi
        _, entry_cols, _ = delay.entries
        support_keys = rows * problem.n_a + cols  # sorted: B is canonical CSR
        keys = pois[delay.entry_rows] * problem.n_a + entry_cols
        fits = len(np.unique(pois)) == len(pois) and bool(
            np.all(np.isin(keys, support_keys, assume_unique=False)))
        if not fits:
            return DelaySlots(delay.entry_rows.copy(), entry_cols.copy(), delay.m, False)
    return DelaySlots(rows, cols, problem.n_p, True)


def structure_key(problem: PrimalProblem, slots: DelaySlots) -> str:
    """A digest of everything a built model depends on (sizes, B, slots)."""
    digest = hashlib.sha1()
    digest.update(np.asarray(problem.B.shape, dtype=np.int64).tobytes())
    for part in (problem.B.indptr, problem.B.indices):
        digest.update(np.asarray(part, dtype=np.int64).tobytes())
    digest.update(problem.B.data.tobytes())
    digest.update(slots.rows.tobytes())
    digest.update(slots.cols.tobytes())
    digest.update(bytes([slots.by_poi]))
    digest.update(np.int64(slots.n_rows).tobytes())
    return digest.hexdigest()


# ---------------------------------------------------------------------------- scaling
def safe_lower(problem: PrimalProblem, lo: FloatArray) -> FloatArray:
    """lo raised, for actuators in a delay row, to half the bound their rows imply: never
    active at a solution (the row implies the full bound), it keeps the outputs away from 0,
    where q / u² (and a power cone) degenerate. Actuators in no row keep their bound,
    negative or not."""
    implied = problem.implied_lower
    return np.where(implied > 0, np.maximum(lo, 0.5 * implied), lo)


def _pull_to_feasible(problem: PrimalProblem, start: FloatArray, cap: FloatArray,
                      steps: int = 30) -> FloatArray:
    """start + θ (cap - start) with the smallest θ in [0, 1] (bisection) that meets every
    delay row: the rows decrease in each output, so θ = 1 qualifies on a feasible PP."""
    if not problem.m_delay or np.all(problem.delay_values(start) <= 0):
        return start
    low, high = 0.0, 1.0
    for _ in range(steps):
        mid = 0.5 * (low + high)
        if np.all(problem.delay_values(start + mid * (cap - start)) <= 0):
            high = mid
        else:
            low = mid
    return start + high * (cap - start)


def feasible_point(problem: PrimalProblem) -> FloatArray:
    """A feasible ū: the box's lower corner pulled towards u_cap (see :func:`_pull_to_feasible`)."""
    lo, hi = problem.energy_box
    lo = np.minimum(np.maximum(lo, problem.implied_lower), hi)
    return _pull_to_feasible(problem, lo, hi)


def _unconstrained_point(problem: PrimalProblem) -> FloatArray | None:
    """The minimiser of J over the box (bounds ∩ energy ∩ implied delay bounds) ignoring the
    coupling by the delay rows, approximated by projecting J's unconstrained minimiser."""
    weight = problem.alpha * problem.energy_weight
    rhs = -(problem.B_op_T @ problem.offset)
    with np.errstate(all="ignore"):
        if problem.n_a <= 300:
            H = (problem.B.T @ problem.B).toarray() + weight * np.eye(problem.n_a)
            try:
                u = np.linalg.solve(H, rhs)
            except np.linalg.LinAlgError:
                return None
        else:
            H = sparse.csc_matrix(problem.B.T @ problem.B
                                  + weight * sparse.identity(problem.n_a))
            u = np.asarray(spsolve(H, rhs)).ravel()
    if not np.all(np.isfinite(u)):
        return None
    lo, hi = problem.energy_box
    lo = np.minimum(np.maximum(lo, problem.implied_lower), hi)
    return _pull_to_feasible(problem, np.clip(u, lo, hi), hi)


@dataclass(frozen=True)
class Scaling:
    """How one instance is scaled for a solver (see the module docstring).

    Attributes
    ----------
    d
        Variable scale per actuator (u = d ∘ ũ), > 0.
    objective
        s = 1 / Ĵ (1 when Ĵ = 0, i.e. u = 0 is optimal with J* = 0).
    estimate
        Ĵ, the objective at the feasible point :attr:`point` (an upper bound on J*).
    point
        The feasible point Ĵ was taken at (a start for solvers that take one).
    """

    d: FloatArray
    objective: float
    estimate: float
    point: FloatArray

    @cached_property
    def root(self) -> float:
        """sqrt(s)."""
        return math.sqrt(self.objective)

    def rescaled(self, estimate: float) -> Scaling:
        """The same variable scale with the objective scaled by 1 / ``estimate``."""
        return Scaling(self.d, _inverse(estimate), estimate, self.point)


def _inverse(estimate: float) -> float:
    return 1.0 / estimate if estimate > 0 and math.isfinite(1.0 / estimate) else 1.0


def variable_scale(problem: PrimalProblem) -> FloatArray:
    """d_j = max(|lo_j|, |hi_j|) of the energy box (1 where the box is {0})."""
    lo, hi = problem.energy_box
    d = np.maximum(np.abs(lo), np.abs(hi))
    return np.where(d > 0, d, 1.0)


def scaling(problem: PrimalProblem) -> Scaling:
    """The :class:`Scaling` of an instance (a few vector operations and one linear solve)."""
    candidates = [feasible_point(problem)]
    unconstrained = _unconstrained_point(problem)
    if unconstrained is not None:
        candidates.append(unconstrained)
    values = [problem.objective(point) for point in candidates]
    best = int(np.argmin(values))
    return Scaling(variable_scale(problem), _inverse(values[best]), values[best],
                   candidates[best])


def objective_scale(problem: PrimalProblem) -> float:
    """s = 1 / Ĵ of :func:`scaling` (so that s J* lies in (0, 1])."""
    return scaling(problem).objective


def energy_multipliers(problem: PrimalProblem, u: FloatArray, bound_dual: FloatArray,
                       near: float = 1e-6) -> FloatArray:
    """λ_E from the multipliers μ_j of the merged box (original scaling; μ > 0 at an upper,
    < 0 at a lower bound): λ_E,j = |μ_j| / (2 Δk_p |u_j|) where the energy radius is the
    binding side *and* u_j sits on it (an interior-point dual of 1e-10 at u = 0 would
    otherwise read as a huge λ_E); an empty battery is a bound, with no multiplier."""
    radius = problem.energy_radius
    mu = np.asarray(bound_dual, dtype=np.float64)
    close = near * np.maximum(radius, 1e-300)
    upper = (radius < problem.u_max) & (mu > 0) & (u >= radius - close)
    lower = (-radius > problem.u_min) & (mu < 0) & (u <= -radius + close)
    side = (upper | lower) & (radius > 0)
    lam = np.zeros(problem.n_a)
    lam[side] = np.abs(mu[side]) / (2.0 * problem.energy_weight * np.abs(u[side]))
    return lam
