"""The primal problem PP (3), held once as data, evaluated and certified from that data.

PP(k) is::

    minimise    J(u) = ||A x̂ + B u - x*||² + α Σ_j Δ k_p u_j²
    subject to  Δ k_p u_j² <= E_res_j                        (energy rows, one per actuator)
                Σ_j coef_ij / u_j² + T_d <= T_th_i           (delay rows, one per POI with a row)
                u_min <= u <= u_max

Every back-end is generated from a :class:`PrimalProblem`; nothing about PP is re-derived
elsewhere. The object is validated once, on construction; A, B and the delay coefficients
are held as CSR matrices (a network's couplings are local, so their number grows with the
network, not with its square). It reads and writes the dense ``wsancvx-pp-v1`` JSON format
and the sparse ``wsancvx-pp-v2`` format, JSON or ``.npz`` (``docs/formats.md``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from wsancvx.errors import ProblemError
from wsancvx.fileio import write_atomic
from wsancvx.problem import fileformat
from wsancvx.typing import FloatArray


def _array(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    """Convert to a finite float array of the given shape, or raise naming the field."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ProblemError(name, f"not an array of numbers ({exc})") from None
    if arr.shape != shape:
        raise ProblemError(name, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ProblemError(name, "contains non-finite numbers (NaN or infinity)")
    return arr


def _scalar(name: str, value: Any, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ProblemError(name, f"expected a number, got {type(value).__name__}")
    number = float(value)
    if not math.isfinite(number):
        raise ProblemError(name, "is not finite")
    if positive and number <= 0:
        raise ProblemError(name, f"must be > 0, got {number}")
    return number


#: Up to this many entries a matrix is multiplied densely: per-step evaluations
#: (certificates, closed loops) are dominated by scipy.sparse's call overhead below it. The
#: dense copy is bounded by this size, so no large instance ever forms one.
DENSE_ENTRIES = 65_536


def _product_operand(matrix: sparse.csr_array) -> FloatArray | sparse.csr_array:
    """The matrix to multiply with: a dense copy when small, else the sparse matrix."""
    rows, cols = matrix.shape
    return matrix.toarray() if rows * cols <= DENSE_ENTRIES else matrix


@njit(cache=True)
def _offset(indptr: NDArray[Any], indices: NDArray[Any], data: FloatArray, x: FloatArray,
            x_star: FloatArray) -> FloatArray:
    """A x - x* for CSR arrays of A: scipy's product loop (each row's products summed in
    stored order from 0), so the same bits, without its ~4 µs of call overhead (a fresh
    instance computes c once per control step)."""
    out = np.empty(indptr.shape[0] - 1)
    for i in range(out.shape[0]):
        total = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            total += data[e] * x[indices[e]]
        out[i] = total - x_star[i]
    return out


Operand: TypeAlias = FloatArray | sparse.csr_array
#: B's product operands (B_op, B_op_T) for the last few B objects, keyed on the object's
#: identity: a closed loop builds a new instance every step around the same B, and forming
#: B' costs more (~50 µs, scipy's conversions) than a small step's compiled solve.
_OPERANDS: dict[int, tuple[sparse.csr_array, tuple[Any, ...], Operand, Operand]] = {}
_OPERANDS_KEPT = 8


def _csr_snapshot(matrix: sparse.csr_array) -> tuple[Any, ...]:
    """The shape and CSR arrays of a matrix by value (what its operands derive from)."""
    return (matrix.shape, matrix.indptr.tobytes(), matrix.indices.tobytes(),
            matrix.data.tobytes())


def _operands(B: sparse.csr_array) -> tuple[Operand, Operand]:
    """(B_op, B_op_T) of B, shared with earlier instances holding the same B object.

    A hit needs the same object *and* the same CSR arrays by value (a byte comparison, a
    few µs at n_a = 3000), so an array changed in place is never served stale operands.
    The shared dense operands are read-only.
    """
    snapshot = _csr_snapshot(B)
    hit = _OPERANDS.get(id(B))
    if hit is not None and hit[0] is B and hit[1] == snapshot:
        return hit[2], hit[3]
    op = _product_operand(B)
    if isinstance(op, np.ndarray):
        op.flags.writeable = False
        op_T = np.ascontiguousarray(op.T)
        op_T.flags.writeable = False
    else:
        op_T = sparse.csr_array(B.T)
    if len(_OPERANDS) >= _OPERANDS_KEPT:
        _OPERANDS.pop(next(iter(_OPERANDS)))
    _OPERANDS[id(B)] = (B, snapshot, op, op_T)  # holding B keeps its id from being reused
    return op, op_T


def _sparse_matrix(name: str, value: Any, shape: tuple[int, int] | None
                   ) -> sparse.csr_array:
    """A finite float64 CSR matrix in canonical form (sorted indices, no duplicates, no
    stored zeros) of the given shape, or raise naming the field.

    Dense input (arrays, nested lists) is converted; a sparse matrix already in that form
    is kept as the same object, so a closed loop that passes one A and B every step
    shares them between its instances.
    """
    if sparse.issparse(value):
        matrix = value if isinstance(value, sparse.csr_array) else sparse.csr_array(value)
        if matrix.dtype != np.float64:
            try:
                matrix = matrix.astype(np.float64)
            except (TypeError, ValueError) as exc:
                raise ProblemError(name, f"not a matrix of numbers ({exc})") from None
        if matrix.ndim != 2:
            raise ProblemError(name, f"expected a 2-D matrix, got {matrix.ndim} dimensions")
        if shape is not None and matrix.shape != shape:
            raise ProblemError(name, f"expected shape {shape}, got {matrix.shape}")
        if not np.all(np.isfinite(matrix.data)):
            raise ProblemError(name, "contains non-finite numbers (NaN or infinity)")
        if (not matrix.has_canonical_format or len(matrix.data) != matrix.indptr[-1]
                or np.any(matrix.data == 0)):
            matrix = matrix.copy()
            matrix.sum_duplicates()
            matrix.eliminate_zeros()
            matrix.prune()
        return matrix
    try:
        dense = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ProblemError(name, f"not an array of numbers ({exc})") from None
    if dense.ndim != 2:
        raise ProblemError(name, f"expected a 2-D array, got {dense.ndim} dimensions")
    dense = _array(name, dense, dense.shape if shape is None else shape)
    return sparse.csr_array(dense)


#: Largest magnitude any quantity PP evaluates may reach (see :func:`_check_magnitudes`):
#: the square or product of two such quantities (a solver's Newton system, a squared
#: residual) stays far below the largest double, 1.8e308.
MAX_MAGNITUDE = 1e150

def _abs_norms(matrix: sparse.csr_array) -> tuple[float, float, float]:
    """(largest absolute row sum, largest absolute column sum, largest |entry|) of a matrix."""
    absolute = abs(matrix)
    with np.errstate(over="ignore"):
        return (float(np.max(absolute.sum(axis=1), initial=0.0)),
                float(np.max(absolute.sum(axis=0), initial=0.0)),
                float(np.max(absolute.data, initial=0.0)))


def _largest(magnitudes: dict[str, float]) -> str:
    """The field with the largest magnitude (the one to blame for an overflow)."""
    return max(magnitudes, key=lambda name: magnitudes[name])


def _check_magnitudes(problem: PrimalProblem) -> None:
    """Reject an instance whose evaluation would overflow, naming the field to blame.

    Every quantity that PP evaluates must be finite and at most :data:`MAX_MAGNITUDE`:
    the outputs at the corners of :attr:`PrimalProblem.box`, the control error
    ||A x̂ + B u - x*||, J, ∇J and ∇²J anywhere in the box, Δ k_p u² at the box corners,
    the delay budgets and, at the implied lower bounds u_j = sqrt(coef_ij / budget_i),
    the delay terms and their derivatives 2 coef_ij / u_j³. Each is bounded from norms of
    the inputs, so the check costs a few vector operations per instance. The implied lower
    bounds must also be positive (a coefficient so small that coef / budget underflows to 0
    is rejected), so that u_j > 0 holds in the box.
    """
    limit = MAX_MAGNITUDE

    def reject(field: str, quantity: str, value: float) -> None:
        raise ProblemError(field, f"{quantity} reaches {value:.3g} (limit {limit:.0e}): "
                                  "evaluating PP would overflow or underflow; rescale the instance")

    weight, alpha = problem.energy_weight, problem.alpha
    with np.errstate(over="ignore", under="ignore"):
        factors = {"alpha": alpha, "dt": problem.dt, "k_p": problem.k_p}
        if not (alpha * weight <= limit and weight <= limit):
            reject(_largest(factors), "α Δ k_p", alpha * weight)
        if not alpha * weight > 0:  # J must stay strictly convex: blame the smallest factor
            reject(min(factors, key=lambda name: factors[name]), "α Δ k_p (underflow to 0)",
                   alpha * weight)
        lo, hi = problem.box
        # an empty box (e.g. a delay row no output meets) makes PP infeasible: the pre-check
        # then evaluates only the full-output point hi
        U = np.where(lo <= hi, np.maximum(np.abs(lo), np.abs(hi)), np.abs(hi))
        if U.size and float(U.max()) > limit:
            j = int(np.argmax(U))
            field = ("u_min" if abs(lo[j]) >= abs(hi[j]) else "u_max")
            if (field == "u_max" and hi[j] < problem.u_max[j]) or (
                    field == "u_min" and lo[j] > problem.u_min[j]):
                field = "E_res"  # the bound comes from the energy row
            reject(field, f"the output bound of actuator {j}", float(U[j]))
        u_big = float(U.max(initial=0.0))
        a_rows, _, a_max = _abs_norms(problem.A)
        b_rows, b_cols, b_max = _abs_norms(problem.B)
        x_hat = float(np.abs(problem.x_hat).max(initial=0.0))
        x_star = float(np.abs(problem.x_star).max(initial=0.0))
        residual = a_rows * x_hat + x_star + b_rows * u_big
        blame = {"A": a_max, "x_hat": x_hat, "x_star": x_star, "B": b_max, "u_max": u_big}
        energy = weight * u_big * u_big
        objective = problem.n_p * residual * residual + alpha * energy * problem.n_a
        gradient = 2.0 * b_cols * residual + 2.0 * alpha * weight * u_big
        hessian = 2.0 * b_cols * b_max + 2.0 * alpha * weight
        for quantity, value in (("the control error ||A x̂ + B u - x*|| over the box", residual),
                                ("J over the box", objective), ("∇J over the box", gradient),
                                ("∇²J", hessian)):
            if not value <= limit:
                reject(_largest(blame), quantity, value)
        if not energy <= limit:
            reject(_largest({"dt": problem.dt, "k_p": problem.k_p, "u_max": u_big}),
                   "Δ k_p u² at the box corners", energy)
        if problem.delay is not None and problem.delay.m:
            _check_delay_magnitudes(problem, limit, reject)


def _check_delay_magnitudes(problem: PrimalProblem, limit: float,
                            reject: Callable[[str, str, float], None]) -> None:
    """The delay part of :func:`_check_magnitudes`."""
    delay = problem.delay
    assert delay is not None
    if float(delay.T_th.max()) > limit:
        reject("delay.T_th", "a delay threshold", float(delay.T_th.max()))
    _, cols, values = delay.entries
    if not len(cols):
        return
    lower = problem.implied_lower[cols]
    if np.any(lower == 0):
        j = int(cols[np.argmax(lower == 0)])
        reject("delay.coef", f"1 / (implied lower bound of actuator {j})² (coef / budget "
                             "underflows to 0)", math.inf)
    with np.errstate(over="ignore", divide="ignore"):
        terms = values / (lower * lower)
        slopes = 2.0 * terms / lower
    worst_term = float(np.bincount(delay.entry_rows, terms, minlength=delay.m).max())
    if not worst_term <= limit:
        reject("delay.coef", "a delay row at the implied lower bounds", worst_term)
    worst_slope = float(slopes.max())
    if not worst_slope <= limit:
        reject("delay.coef", "a delay derivative 2 coef / u³ at the implied lower bounds",
               worst_slope)


@dataclass(frozen=True)
class DelayRows:
    """The delay rows Σ_j coef_ij / u_j² + T_d <= T_th_i.

    Attributes
    ----------
    coef
        m × n_a non-negative coefficients, held as a CSR matrix of the positive ones (dense
        input is converted); coef_ij > 0 forces u_j > 0.
    T_th
        m thresholds, each > T_d.
    T_d
        Communication and computing time.
    poi
        The POI index of each row (for reports); ``0..m-1`` when not given.
    """

    coef: sparse.csr_array
    T_th: FloatArray
    T_d: float
    poi: NDArray[np.int64]

    @cached_property
    def m(self) -> int:
        """Number of delay rows (kept: a solve asks ~15 times, scipy's shape costs ~0.5 µs)."""
        return int(self.coef.shape[0])

    @cached_property
    def budget(self) -> FloatArray:
        """T_th - T_d: the delay each row may spend."""
        return self.T_th - self.T_d

    @cached_property
    def entries(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
        """The positive coefficients row by row as CSR arrays (indptr, columns, values).

        Columns ascend within a row, so ``columns[indptr[i]]`` is row i's first actuator.
        """
        coef = self.coef
        return (coef.indptr.astype(np.int64, copy=False),
                coef.indices.astype(np.int64, copy=False), coef.data)

    @cached_property
    def row_nnz(self) -> NDArray[np.int64]:
        """Number of actuators in each row."""
        return np.diff(self.entries[0])

    @cached_property
    def entry_rows(self) -> NDArray[np.int64]:
        """The row of each entry of :attr:`entries`."""
        return np.repeat(np.arange(self.m, dtype=np.int64), self.row_nnz)

    def entries_of(self, rows: NDArray[np.int64]
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
        """The entries of some rows: (position in ``rows``, column, value).

        Index arithmetic on :attr:`entries`; scipy's row fancy-indexing costs ~40 µs a call,
        more than a whole small control step's inner layer.
        """
        indptr, cols, values = self.entries
        start = indptr[rows]
        lengths = indptr[np.asarray(rows) + 1] - start
        position = np.repeat(np.arange(len(lengths), dtype=np.int64), lengths)
        offset = np.arange(int(lengths.sum()), dtype=np.int64) - np.repeat(
            np.cumsum(lengths) - lengths, lengths)
        index = np.repeat(start, lengths) + offset
        return position, cols[index], values[index]

    @property
    def coef_csr(self) -> sparse.csr_array:
        """The coefficients as a sparse matrix (the same object as :attr:`coef`)."""
        return self.coef

    @cached_property
    def coef_op(self) -> FloatArray | sparse.csr_array:
        """The coefficients for products: dense when small (sparse calls cost ~10 µs each)."""
        return _product_operand(self.coef)

    @cached_property
    def coef_op_T(self) -> FloatArray | sparse.csr_array:
        """The transpose of :attr:`coef_op`, for products with multipliers."""
        return _product_operand(sparse.csr_array(self.coef.T))


@dataclass(frozen=True)
class Feasibility:
    """Result of the closed-form feasibility check.

    Every delay function decreases in each u_j, so PP is feasible iff every row holds at
    the largest admissible outputs ``u_cap = min(u_max, sqrt(E_res / (Δ k_p)))``.
    """

    feasible: bool
    u_cap: FloatArray
    infeasible_rows: list[int]
    infeasible_actuators: list[int]
    row_slack: FloatArray

    @property
    def strictly_feasible(self) -> bool:
        """Whether u_cap satisfies every delay row strictly (an interior point exists)."""
        return self.feasible and bool(np.all(self.row_slack > 0))


@dataclass(frozen=True, eq=False)
class PrimalProblem:
    """PP (3) as data. Construct directly, from :meth:`from_dict` or :meth:`load`.

    Parameters
    ----------
    A, B
        System and input matrices (n_p × n_p, n_p × n_a), held as CSR matrices in canonical
        form (dense input is converted; see :func:`_sparse_matrix`).
    x_hat, x_star
        State estimate x(k|k) and requirement x* (n_p).
    alpha, dt, k_p
        Energy weight α, sampling period Δ, power coefficient k_p (all > 0).
    u_min, u_max
        Output bounds (n_a), u_min <= u_max.
    E_res
        Residual energy E_j^r(k) >= 0 (n_a).
    delay
        Optional delay rows.
    """

    A: sparse.csr_array
    B: sparse.csr_array
    x_hat: FloatArray
    x_star: FloatArray
    alpha: float
    dt: float
    k_p: float
    u_min: FloatArray
    u_max: FloatArray
    E_res: FloatArray
    delay: DelayRows | None = None
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        B = _sparse_matrix("B", self.B, None)
        n_p, n_a = B.shape
        set_ = object.__setattr__
        set_(self, "B", B)
        set_(self, "A", _sparse_matrix("A", self.A, (n_p, n_p)))
        for name in ("x_hat", "x_star"):
            set_(self, name, _array(name, getattr(self, name), (n_p,)))
        for name in ("u_min", "u_max", "E_res"):
            set_(self, name, _array(name, getattr(self, name), (n_a,)))
        for name in ("alpha", "dt", "k_p"):
            set_(self, name, _scalar(name, getattr(self, name)))
        bad = np.flatnonzero(self.u_min > self.u_max)
        if len(bad):
            raise ProblemError("u_min", f"u_min > u_max for actuator(s) {bad[:5].tolist()}")
        if np.any(self.E_res < 0):
            raise ProblemError("E_res", "residual energy must be >= 0")
        if self.delay is not None:
            set_(self, "delay", _validate_delay(self.delay, n_p, n_a))
        _check_magnitudes(self)

    @classmethod
    def _trusted(cls, *, delay: DelayRows | None, meta: dict[str, Any],
                 **fields: Any) -> PrimalProblem:
        """An instance the library builds itself each control step (problem/construction.py).

        Its constant parts (A, B, x*, the bounds, α, Δ, k_p) come from a validated
        scenario as float arrays of the right shapes, and its delay rows from formulas
        that keep coefficients >= 0 and T_th > T_d; re-validating them every step (shape
        conversions, the overflow bounds of :func:`_check_magnitudes`) costs more than a
        small step's solve. What changes per step and could be corrupt — x̂ from an
        estimator, E_res, the delay rows' numbers — is still checked to be finite (and
        E_res >= 0), and the certificate evaluates every answer from these arrays as
        always: an instance that overflows certifies nothing. Not for user data: use the
        constructor, :meth:`from_dict` or :meth:`load`.
        """
        problem = cls.__new__(cls)
        set_ = object.__setattr__
        for name, value in fields.items():
            set_(problem, name, value)
        if delay is not None:
            # canonical CSR (and finite) as the evaluation code expects; kept when already so
            coef = _sparse_matrix("delay.coef", delay.coef, None)
            if coef is not delay.coef:
                delay = DelayRows(coef=coef, T_th=delay.T_th, T_d=delay.T_d, poi=delay.poi)
        set_(problem, "delay", delay)
        set_(problem, "meta", meta)
        checked = [("x_hat", problem.x_hat), ("E_res", problem.E_res)]
        if delay is not None:
            checked += [("delay.T_th", delay.T_th)]
        for name, value in checked:
            if not np.all(np.isfinite(value)):
                raise ProblemError(name, "contains non-finite numbers (NaN or infinity)")
        if np.any(problem.E_res < 0):
            raise ProblemError("E_res", "residual energy must be >= 0")
        return problem

    # ----------------------------------------------------------------- sizes
    @cached_property
    def n_a(self) -> int:
        """Number of actuators (variables)."""
        return int(self.B.shape[1])

    @property
    def n_p(self) -> int:
        """Number of POIs (states)."""
        return int(self.B.shape[0])

    @property
    def m_delay(self) -> int:
        """Number of delay rows."""
        return 0 if self.delay is None else self.delay.m

    @cached_property
    def delay_csr(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray]:
        """(indptr, columns, values, budget): :attr:`DelayRows.entries` and the rows' budgets;
        empty arrays (one row pointer) without delay rows (kept: a solve reads it ~6 times)."""
        if self.delay is None or not self.delay.m:
            empty = np.zeros(0, dtype=np.int64)
            return np.zeros(1, dtype=np.int64), empty, np.zeros(0), np.zeros(0)
        indptr, cols, values = self.delay.entries
        return indptr, cols, values, self.delay.budget

    @property
    def energy_weight(self) -> float:
        """Δ k_p: the energy E_j = Δ k_p u_j² of one step."""
        return self.dt * self.k_p

    @cached_property
    def offset(self) -> FloatArray:
        """c = A x̂ - x*, so that the control error is ||c + B u||²."""
        A = self.A
        if isinstance(A, sparse.csr_array | sparse.csr_matrix) and A.dtype == np.float64:
            return _offset(A.indptr, A.indices, A.data, self.x_hat, self.x_star)
        return np.asarray(A @ self.x_hat).ravel() - self.x_star

    @cached_property
    def offset_gradient(self) -> FloatArray:
        """2 B'c: the part of ∇J that does not depend on u."""
        return np.asarray(2.0 * (self.B_op_T @ self.offset)).ravel()

    @cached_property
    def energy_radius(self) -> FloatArray:
        """sqrt(E_res / (Δ k_p)): the energy rows as |u_j| <= radius_j."""
        return np.sqrt(self.E_res / self.energy_weight)

    @cached_property
    def box(self) -> tuple[FloatArray, FloatArray]:
        """Bounds implied by the bounds, energy rows and delay rows together.

        A delay row i alone forces coef_ij / u_j² <= T_th_i - T_d, i.e.
        u_j >= sqrt(coef_ij / (T_th_i - T_d)) > 0 for every actuator j with a positive
        coefficient in row i; an actuator in no delay row keeps its lower bound
        max(u_min_j, -sqrt(E_res_j / (Δ k_p))), negative outputs included. The box contains
        the feasible set and is empty when an actuator cannot meet its bounds and its energy
        row together.
        """
        lo, hi = self.energy_box
        lo = lo.copy()
        implied = self.implied_lower
        in_rows = implied > 0
        lo[in_rows] = np.maximum(lo[in_rows], implied[in_rows])
        return lo, hi.copy()

    @cached_property
    def energy_box(self) -> tuple[FloatArray, FloatArray]:
        """The bounds intersected with the energy rows (read-only):
        max(u_min, -R) <= u <= min(u_max, R), R = sqrt(E_res / (Δ k_p))."""
        lo = np.maximum(self.u_min, -self.energy_radius)
        hi = np.minimum(self.u_max, self.energy_radius)
        lo.flags.writeable = hi.flags.writeable = False
        return lo, hi

    @cached_property
    def implied_lower(self) -> FloatArray:
        """max_i sqrt(coef_ij / (T_th_i - T_d)) for each actuator j (0 in no delay row).

        Positive exactly for the actuators with a positive coefficient in some row (the
        validation rejects coefficients so small that this underflows to 0).
        """
        implied = np.zeros(self.n_a)
        if self.delay is not None and self.delay.m:
            _, cols, values = self.delay.entries
            np.maximum.at(implied, cols, values / self.delay.budget[self.delay.entry_rows])
        implied = np.sqrt(implied)
        implied.flags.writeable = False
        return implied

    @cached_property
    def bound_scale(self) -> FloatArray:
        """The scale a bound violation of each actuator is measured against (n_a, > 0).

        The box width u_max_j - u_min_j; for a zero-width box (a fixed output) the bound's
        magnitude |u_min_j|; for an output fixed at 0 the largest width or bound magnitude
        of any actuator (the problem's output scale), and 1 when every output is fixed at 0.
        """
        width = self.u_max - self.u_min
        magnitude = np.maximum(np.abs(self.u_min), np.abs(self.u_max))
        output_scale = float(max(width.max(initial=0.0), magnitude.max(initial=0.0)))
        fallback = np.where(magnitude > 0, magnitude, output_scale if output_scale > 0 else 1.0)
        return np.where(width > 0, width, fallback)

    # ------------------------------------------------------------ evaluation
    def _at_last_point(self, name: str, u: FloatArray,
                       compute: Callable[[FloatArray], FloatArray]) -> FloatArray:
        """``compute(u)``, remembered for the last u (a certificate evaluates one point ~3×).

        The instance is immutable and u is compared by value; the remembered array is
        read-only, so a caller cannot change it behind the memo's back.
        """
        key = u.tobytes()
        slot = "_last_" + name
        hit = self.__dict__.get(slot)
        if hit is not None and hit[0] == key:
            return hit[1]  # type: ignore[no-any-return]
        value = compute(u)
        value.flags.writeable = False
        self.__dict__[slot] = (key, value)
        return value

    def _residual(self, u: FloatArray) -> FloatArray:
        """c + B u, the predicted control error."""
        return self._at_last_point("residual", u, lambda v: self.offset + self.B_op @ v)

    def objective_parts(self, u: ArrayLike) -> tuple[float, float]:
        """(J1, J2): control error ||A x̂ + B u - x*||² and α Σ_j E_j."""
        u = np.asarray(u, dtype=np.float64)
        residual = self._residual(u)
        return float(residual @ residual), float(self.alpha * self.energy_weight * (u @ u))

    def objective(self, u: ArrayLike) -> float:
        """J(u) = J1 + J2."""
        j1, j2 = self.objective_parts(u)
        return j1 + j2

    def gradient(self, u: ArrayLike) -> FloatArray:
        """∇J(u) = 2 B'(c + B u) + 2 α Δ k_p u."""
        u = np.asarray(u, dtype=np.float64)
        return self._at_last_point("gradient", u, lambda v: 2.0 * (
            self.B_op_T @ self._residual(v)) + 2.0 * self.alpha * (self.energy_weight * v))

    @property
    def B_csr(self) -> sparse.csr_array:
        """B as a sparse matrix (the same object as :attr:`B`)."""
        return self.B

    @cached_property
    def B_op(self) -> FloatArray | sparse.csr_array:
        """B for products: dense when small, else sparse (a step is then linear in n_a);
        shared by the instances built around the same B (see :func:`_operands`)."""
        return self._B_operands[0]

    @cached_property
    def B_op_T(self) -> FloatArray | sparse.csr_array:
        """The transpose of :attr:`B_op` (shared like it)."""
        return self._B_operands[1]

    @cached_property
    def _B_operands(self) -> tuple[Operand, Operand]:
        """(B_op, B_op_T), looked up once per instance."""
        return _operands(self.B)

    @cached_property
    def objective_hessian_sparse(self) -> sparse.csr_array:
        """∇²J as a sparse matrix (block diagonal over the subsystems)."""
        B = self.B
        weight = 2.0 * self.alpha * self.energy_weight
        return sparse.csr_array(2.0 * (B.T @ B) + weight * sparse.identity(self.n_a))

    @cached_property
    def objective_hessian(self) -> FloatArray:
        """∇²J = 2 B'B + 2 α Δ k_p I (constant), dense: for small instances only (n_a²)."""
        return np.asarray(self.objective_hessian_sparse.toarray())

    def energy_values(self, u: ArrayLike) -> FloatArray:
        """g_E(u) = Δ k_p u² - E_res (feasible when <= 0)."""
        u = np.asarray(u, dtype=np.float64)
        return self.energy_weight * u * u - self.E_res

    def delay_values(self, u: ArrayLike) -> FloatArray:
        """g_T(u) = Σ_j coef_ij / u_j² + T_d - T_th (inf where a term has u_j <= 0)."""
        if self.delay is None:
            return np.zeros(0)
        return self.delay_terms(u) - self.delay.budget

    def delay_terms(self, u: ArrayLike) -> FloatArray:
        """G_i(u) = Σ_j coef_ij / u_j² (the actuation delay of each row)."""
        if self.delay is None:
            return np.zeros(0)
        return self._at_last_point("delay_terms", np.asarray(u, dtype=np.float64),
                                   self._delay_terms)

    def _delay_terms(self, u: FloatArray) -> FloatArray:
        assert self.delay is not None
        _, cols, values = self.delay.entries
        u_entry = u[cols]
        # entries are the positive coefficients, so a term at u_j <= 0 is coef / 0 = inf
        with np.errstate(divide="ignore"):
            terms = values / np.where(u_entry > 0, u_entry, 0.0) ** 2
        return np.bincount(self.delay.entry_rows, terms, minlength=self.delay.m).astype(
            np.float64, copy=False)

    def delay_jacobian(self, u: ArrayLike) -> sparse.csr_matrix:
        """∂g_T/∂u = -2 coef_ij / u_j³ (sparse, m × n_a)."""
        assert self.delay is not None
        u = np.asarray(u, dtype=np.float64)
        with np.errstate(divide="ignore", over="ignore"):  # u_j -> 0: an infinite slope
            scale = -2.0 / u**3
        return sparse.csr_array(self.delay.coef.multiply(scale[None, :]))

    @cached_property
    def _energy_empty(self) -> NDArray[np.bool_]:
        """Actuators with an empty battery (E_res_j = 0: the energy row is the bound u_j = 0)."""
        return self.E_res == 0

    def violations(self, u: ArrayLike) -> dict[str, float]:
        """Largest relative violation of each constraint family (0 where all hold).

        Each constraint is measured against its own scale (``docs/certificate.md``):

        * energy rows: (Δ k_p u_j² - E_res_j) / E_res_j; an empty battery (E_res_j = 0) is
          the bound u_j = 0, measured as |u_j| / :attr:`bound_scale`;
        * delay rows: (Σ_j coef_ij / u_j² + T_d - T_th_i) / (T_th_i - T_d) (inf where a term
          has u_j <= 0);
        * bounds: (u_min_j - u_j) / :attr:`bound_scale` and (u_j - u_max_j) / :attr:`bound_scale`
          (the box width u_max_j - u_min_j).
        """
        u = np.asarray(u, dtype=np.float64)
        scale = self.bound_scale
        empty = self._energy_empty
        # one product and one reduction per family: certificates call this every step
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            energy = np.where(empty, np.abs(u) / scale,
                              self.energy_values(u) / np.where(empty, 1.0, self.E_res))
        out = {
            "energy": float(energy.max(initial=0.0)),
            "bounds": float((np.maximum(self.u_min - u, u - self.u_max) / scale
                             ).max(initial=0.0)),
            "delay": 0.0,
        }
        if self.delay is not None and self.delay.m:
            relative = self.delay_terms(u) / self.delay.budget
            out["delay"] = max(float(relative.max()) - 1.0, 0.0)
        return {key: value if not math.isnan(value) else math.inf for key, value in out.items()}

    def max_violation(self, u: ArrayLike) -> float:
        """The largest relative constraint violation (0 when feasible; inf off the domain)."""
        return max(self.violations(u).values())

    def lagrangian(self, u: ArrayLike, lam_energy: ArrayLike, lam_delay: ArrayLike) -> float:
        """L(u, λ) = J(u) + λ_E' g_E(u) + λ_T' g_T(u) (bounds kept as a box)."""
        u = np.asarray(u, dtype=np.float64)
        value = self.objective(u) + float(np.dot(lam_energy, self.energy_values(u)))
        if self.delay is not None and self.delay.m:
            lam_delay = np.asarray(lam_delay, dtype=np.float64)
            active = lam_delay > 0
            value += float(np.dot(lam_delay[active], self.delay_values(u)[active]))
        return value

    def lagrangian_gradient(
        self, u: ArrayLike, lam_energy: ArrayLike, lam_delay: ArrayLike
    ) -> FloatArray:
        """∇_u L(u, λ)."""
        u = np.asarray(u, dtype=np.float64)
        grad = self.gradient(u) + (2.0 * self.energy_weight) * (np.asarray(lam_energy) * u)
        if self.delay is not None and self.delay.m:
            # ∂g_T/∂u' λ = -2 (coef' λ)_j / u_j³, without forming the Jacobian; actuators
            # in no weighted row (u_j may be 0 there) get no term
            weights = np.asarray(self.delay.coef_op_T @ np.asarray(lam_delay, np.float64))
            weights = weights.ravel()
            np.subtract(grad, 2.0 * weights / np.where(weights != 0, u, 1.0) ** 3, out=grad)
        return np.asarray(grad)

    # ----------------------------------------------------------- feasibility
    def feasibility(self) -> Feasibility:
        """Closed-form feasibility: each delay row at the largest admissible outputs."""
        return self._feasibility

    @cached_property
    def _feasibility(self) -> Feasibility:
        # The instance is immutable, so the check is computed once per instance.
        lower, u_cap = self.energy_box
        bad_actuators = np.flatnonzero(lower > u_cap + 1e-12 * self.bound_scale)
        if self.delay is not None and self.delay.m:
            slack = self.delay.budget - self.delay_terms(u_cap)
            bad_rows = self.delay.poi[~(slack >= 0)].tolist()
        else:
            slack = np.zeros(0)
            bad_rows = []
        return Feasibility(
            feasible=not bad_rows and len(bad_actuators) == 0,
            u_cap=u_cap,
            infeasible_rows=bad_rows,
            infeasible_actuators=bad_actuators.tolist(),
            row_slack=slack,
        )

    # ---------------------------------------------------------------- variants
    def without_delay(self) -> PrimalProblem:
        """The same problem with its delay rows removed (a box-constrained QP)."""
        return self.replace(delay=None)

    def replace(self, **changes: Any) -> PrimalProblem:
        """Return a validated copy with some fields changed."""
        fields = {
            name: getattr(self, name)
            for name in ("A", "B", "x_hat", "x_star", "alpha", "dt", "k_p", "u_min", "u_max",
                         "E_res", "delay", "meta")
        }
        fields.update(changes)
        return PrimalProblem(**fields)

    # ------------------------------------------------------------------- I/O
    def to_dict(self, format: str = "v1") -> dict[str, Any]:
        """The ``wsancvx-pp-v1`` (dense) or ``wsancvx-pp-v2`` (CSR) representation, in
        plain JSON types."""
        if format == "v2":
            return fileformat.to_dict_v2(self)
        if format != "v1":
            raise ProblemError("format", f"unknown format {format!r}; use v1 or v2")
        return fileformat.to_dict(self)

    @classmethod
    def from_dict(cls, data: Any) -> PrimalProblem:
        """Validate untrusted ``wsancvx-pp-v1`` or ``wsancvx-pp-v2`` data and build the problem.

        The format's structure (keys, list lengths, declared sizes, CSR arrays) is checked by
        :func:`wsancvx.problem.fileformat.read_fields` (v1) or
        :func:`~wsancvx.problem.fileformat.read_fields_v2` (v2) before the problem is built;
        the values are validated once, on construction.
        """
        v2 = isinstance(data, dict) and str(data.get("format")) == fileformat.FORMAT_V2
        return cls._from_fields(fileformat.read_fields_v2(data) if v2
                                else fileformat.read_fields(data))

    @classmethod
    def _from_fields(cls, fields: dict[str, Any]) -> PrimalProblem:
        delay = fields.pop("delay")
        return cls(**fields, delay=None if delay is None else DelayRows(**delay))

    def save(self, path: str | Path, format: str = "auto") -> str:
        """Write the instance atomically; return the format written (``"v1"`` or ``"v2"``).

        ``format``: ``auto`` (v2 for a ``.npz`` path or more than
        :data:`~wsancvx.problem.fileformat.V1_LIMIT` POIs or actuators, else v1), ``v1`` or
        ``v2``. A ``.npz`` path gets the binary container, any other path JSON.
        """
        chosen = fileformat.choose_format(path, self.n_p, self.n_a, format)
        if Path(path).suffix.lower() == fileformat.NPZ_SUFFIX:
            write_atomic(path, fileformat.write_npz(self))
        else:
            write_atomic(path, json.dumps(self.to_dict(chosen)))
        return chosen

    @classmethod
    def load(cls, path: str | Path) -> PrimalProblem:
        """Read and validate an instance file: a ``.npz`` container (v2, no pickles) or JSON
        (v1 or v2, by its ``format`` key; no pickle, no eval)."""
        if Path(path).suffix.lower() == fileformat.NPZ_SUFFIX:
            return cls._from_fields(fileformat.read_fields_v2(fileformat.read_npz(path)))
        return cls.from_dict(fileformat.read_json(path))


def _validate_delay(delay: DelayRows, n_p: int, n_a: int) -> DelayRows:
    coef: Any = delay.coef
    if not sparse.issparse(coef):
        try:
            coef = np.asarray(coef, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ProblemError("delay.coef", f"not an array of numbers ({exc})") from None
        if coef.size == 0:
            coef = coef.reshape(0, n_a)  # no rows: [] or an empty (0, n_a) block
    if coef.ndim != 2:
        raise ProblemError("delay.coef", "expected a 2-D array")
    m = coef.shape[0]
    coef = _sparse_matrix("delay.coef", coef, (m, n_a))
    T_th = _array("delay.T_th", delay.T_th, (m,))
    T_d = _scalar("delay.T_d", delay.T_d, positive=False)
    if T_d < 0:
        raise ProblemError("delay.T_d", "must be >= 0")
    if np.any(coef.data < 0):
        raise ProblemError("delay.coef", "delay coefficients must be >= 0")
    bad = np.flatnonzero(~(T_th > T_d))
    if len(bad):
        raise ProblemError("delay.T_th", f"T_th <= T_d in row(s) {bad[:5].tolist()}")
    poi_raw = np.asarray(delay.poi)
    if poi_raw.size == 0:
        poi_raw = poi_raw.astype(np.int64).reshape(0)
    if poi_raw.shape != (m,) or (m and not np.issubdtype(poi_raw.dtype, np.integer)):
        raise ProblemError("delay.poi", f"expected {m} integer POI indices")
    poi = poi_raw.astype(np.int64)
    if m and (poi.min() < 0 or poi.max() >= n_p):
        raise ProblemError("delay.poi", f"POI index outside 0..{n_p - 1}")
    return DelayRows(coef=coef, T_th=T_th, T_d=T_d, poi=poi)
