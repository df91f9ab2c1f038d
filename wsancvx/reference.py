"""Reference problems with closed-form answers, and the one table of tolerances.

Every method is tested against these (``tests/test_methods.py``); the comparison harness
uses the same tolerances to judge success.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wsancvx.problem import DelayRows, PrimalProblem

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Tolerance:
    """How close a method must come to a reference answer.

    Attributes
    ----------
    objective
        Relative objective error |J - J*| / max(1, |J*|).
    violation
        Largest relative constraint violation.
    u
        Largest absolute output error.
    """

    objective: float
    violation: float
    u: float


#: One table for every method. Methods not listed use ``DEFAULT_TOLERANCE``.
TOLERANCES: dict[str, Tolerance] = {
    "clarabel": Tolerance(1e-8, 1e-8, 1e-5),
    "ipopt": Tolerance(1e-7, 1e-7, 1e-4),
    "sumt": Tolerance(1e-6, 1e-6, 1e-3),
    "lda": Tolerance(1e-6, 1e-6, 1e-3),
}
DEFAULT_TOLERANCE = Tolerance(1e-6, 1e-6, 1e-3)

#: Methods shipped to show how they behave, not claimed to reach the optimum. Algorithm 2 as
#: printed stops when ||Δu||² <= ε and ||Δλ||² <= ε with ε = 0.01 in absolute terms; with a
#: stable δ (1e-3) both tests pass after a few iterations, far from the optimum (measured in
#: docs/lda.md). They are judged by the default tolerance like every method (and fail it);
#: the reference tests only check that they terminate with a result.
NOT_CONVERGENT: frozenset[str] = frozenset({"lda-paper"})


def tolerance(method: str) -> Tolerance:
    """The tolerance of a method (the QP methods share the default)."""
    return TOLERANCES.get(method, DEFAULT_TOLERANCE)


@dataclass(frozen=True)
class ReferenceProblem:
    """A small PP with a known answer.

    Attributes
    ----------
    name
        Short identifier (used in test ids).
    problem
        The instance.
    u_star
        The optimal outputs (``None`` when infeasible).
    lam_delay
        Known delay-row multipliers, if any.
    infeasible_rows
        POIs whose rows cannot be met (empty when feasible).
    """

    name: str
    problem: PrimalProblem
    u_star: FloatArray | None
    lam_delay: FloatArray | None = None
    infeasible_rows: tuple[int, ...] = ()

    @property
    def feasible(self) -> bool:
        """Whether the instance has a solution."""
        return self.u_star is not None


def _pp(B: list[list[float]], x_star: list[float], u_max: list[float], E_res: list[float],
        delay: DelayRows | None = None) -> PrimalProblem:
    """Unit-weight instance: A = I, x̂ = 0, α = Δ = k_p = 1, so J = ||B u - x*||² + ||u||²."""
    B_arr = np.asarray(B, dtype=np.float64)
    n_p, n_a = B_arr.shape
    return PrimalProblem(
        A=np.eye(n_p), B=B_arr, x_hat=np.zeros(n_p), x_star=np.asarray(x_star, dtype=float),
        alpha=1.0, dt=1.0, k_p=1.0, u_min=np.zeros(n_a), u_max=np.asarray(u_max, dtype=float),
        E_res=np.asarray(E_res, dtype=float), delay=delay,
    )


def _delay(coef: list[list[float]], budget: list[float], poi: list[int]) -> DelayRows:
    T_d = 1.0
    return DelayRows(coef=np.asarray(coef, dtype=float),
                     T_th=np.asarray(budget, dtype=float) + T_d, T_d=T_d,
                     poi=np.asarray(poi, dtype=np.int64))


def reference_problems() -> list[ReferenceProblem]:
    """The reference set; each answer follows from the KKT conditions by hand.

    * ``interior``: separable, u* = x* / 2.
    * ``bound``: u_1 capped at 0.5 by its bound.
    * ``energy``: |u_2| <= 1 by its energy row.
    * ``delay``: 4 / u² <= 1 forces u = 2 (λ = 4).
    * ``delay-coupled``: 1/u_1² + 1/u_2² <= 1/2 with a shared POI: u* = (2, 2), λ = 16.
    * ``infeasible``: 100 / u² <= 1 with u <= 5.
    """
    return [
        ReferenceProblem("interior", _pp([[1, 0], [0, 1]], [2, 4], [10, 10], [1e3, 1e3]),
                         np.array([1.0, 2.0])),
        ReferenceProblem("bound", _pp([[1, 0], [0, 1]], [2, 4], [0.5, 10], [1e3, 1e3]),
                         np.array([0.5, 2.0])),
        ReferenceProblem("energy", _pp([[1, 0], [0, 1]], [2, 4], [10, 10], [1e3, 1.0]),
                         np.array([1.0, 1.0])),
        ReferenceProblem("delay", _pp([[1]], [2], [10], [1e3], _delay([[4]], [1], [0])),
                         np.array([2.0]), lam_delay=np.array([4.0])),
        ReferenceProblem("delay-coupled",
                         _pp([[1, 1]], [4], [10, 10], [1e3, 1e3], _delay([[1, 1]], [0.5], [0])),
                         np.array([2.0, 2.0]), lam_delay=np.array([16.0])),
        ReferenceProblem("infeasible",
                         _pp([[1]], [2], [5], [1e3], _delay([[100]], [1], [0])),
                         None, infeasible_rows=(0,)),
    ]
