"""Numerical safeguards shared by the federated and the centralized filter.

Undetectable subspace
    The states of a subsystem that no reading can ever observe and whose modes do not decay
    (the A-invariant subspace N_d of the unobservable subspace of (A, C) for the eigenvalues
    |λ| ≥ 1) have an error variance that grows without bound, e.g. 1.6^{2k} on
    ``build_scenario(preset("paper", deployment="uniform"), 19)``. Left alone it reaches
    10^15 within 36 steps; the covariance then has a condition number beyond double
    precision, rounding leaks into the observed states and Cholesky fails. Because N_d is
    A-invariant and C N_d = 0, the error of the states outside N_d evolves independently of
    N_d (Kalman's observability decomposition), so scaling the covariance *inside* N_d by
    the congruence D P D, D = I − (1 − s) Π_d, changes neither the estimate nor the
    covariance of the observed part — only the (meaningless) variance of N_d, which is held
    at ``variance_ceiling``. The states that load on N_d are reported as diverging.

Fallbacks (counted)
    A matrix that must be positive definite but whose Cholesky factorisation fails is
    symmetrised and its eigenvalues are floored at ``EIGEN_FLOOR`` times its largest one;
    a covariance whose largest eigenvalue still exceeds twice the ceiling (a mode that is
    observable in principle but has gone unobserved for long) has its eigenvalues clamped
    at the ceiling. Each such repair is counted in ``EstimateRecord.repairs`` and the
    states it touches are reported as diverging; unlike the N_d scaling these repairs change
    the estimate (they are a last resort, not part of the filter).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import null_space, schur
from scipy.linalg.lapack import dpotrf, dpotrs

from wsancvx.errors import EstimationError
from wsancvx.typing import BoolArray, FloatArray

#: Relative eigenvalue floor of the positive-definite fallback.
EIGEN_FLOOR = 1e-12
#: Default ceiling of the error variance of a state nobody can observe (°C²).
VARIANCE_CEILING = 1e6
#: Eigenvalues above this multiple of the ceiling are clamped (:meth:`Repairs.clamp`).
CLAMP_FACTOR = 2.0
#: A state "loads" on a subspace when the squared norm of its projection exceeds this.
LOADING = 1e-6


def symmetrize(M: FloatArray) -> FloatArray:
    """(M + M') / 2."""
    return 0.5 * (M + M.T)


def cholesky_inverse(S: FloatArray, eye: FloatArray | None = None) -> FloatArray:
    """Inverse of a symmetric matrix through its lower Cholesky factor (LAPACK potrf and
    potrs: what scipy's cho_factor / cho_solve call, without their per-call checks, which
    cost more than the factorisation of the small blocks a filter step inverts by the
    thousand). ``eye`` is the identity of S's size when the caller has one (inverting a
    stack of matrices of one size).

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``S`` is not numerically positive definite.
    """
    c, info = dpotrf(S, lower=1, clean=0)
    if info != 0:
        raise np.linalg.LinAlgError(f"potrf: info {info} (not positive definite)")
    x, info = dpotrs(c, np.eye(S.shape[0]) if eye is None else eye, lower=1)
    if info != 0:  # pragma: no cover - potrs fails only on invalid arguments
        raise np.linalg.LinAlgError(f"potrs: info {info}")
    return symmetrize(x)


def inv_pd(M: FloatArray, what: str = "covariance") -> FloatArray:
    """Inverse of a symmetric positive-definite matrix through its Cholesky factor.

    Raises
    ------
    EstimationError
        When ``M`` is not positive definite (used to check user input such as P0).
    """
    if M.size == 0:
        return M.copy()
    if not np.all(np.isfinite(M)):
        raise EstimationError(what, "not positive definite (contains non-finite numbers)")
    try:
        return cholesky_inverse(symmetrize(np.asarray(M, dtype=float)))
    except np.linalg.LinAlgError as exc:
        raise EstimationError(what, f"not positive definite ({exc})") from exc


class Repairs:
    """Counter of the numerical fallbacks of one filter step, and the states they touched."""

    def __init__(self, n: int) -> None:
        self.count = 0
        self.touched = np.zeros(n, dtype=bool)

    def inv_pd(self, M: FloatArray, states: np.ndarray) -> FloatArray:
        """Inverse of ``M``; if it is not numerically PD, the floored eigen-inverse (counted)."""
        if M.size == 0:
            return M.copy()
        if np.all(np.isfinite(M)):
            try:
                return cholesky_inverse(symmetrize(M))
            except np.linalg.LinAlgError:
                pass
        self._note(states)
        return floored_inverse(M)

    def clamp(self, P: FloatArray, ceiling: float, states: np.ndarray) -> FloatArray:
        """Clamp to ``ceiling`` the eigenvalues of P above CLAMP_FACTOR · ceiling (counted;
        a last resort). The margin leaves alone a covariance whose undetectable part was
        just scaled to the ceiling and which its cross terms lift a little above it."""
        if not np.trace(P) > CLAMP_FACTOR * ceiling:  # cheap test first: λ_max <= trace
            return P
        w, V = np.linalg.eigh(symmetrize(P))
        over = w > CLAMP_FACTOR * ceiling
        if not over.any():
            return P
        self._note(states[np.sum(V[:, over] ** 2, axis=1) > LOADING])
        return np.asarray(symmetrize((V * np.minimum(w, ceiling)) @ V.T), dtype=float)

    def ensure_pd(self, P: FloatArray, states: np.ndarray) -> FloatArray:
        """P itself when Cholesky succeeds, else P with floored eigenvalues (counted)."""
        try:
            np.linalg.cholesky(P)
            return P
        except np.linalg.LinAlgError:
            w, V = np.linalg.eigh(symmetrize(P))
            floor = EIGEN_FLOOR * max(float(w[-1]), 1.0)
            self._note(states[np.sum(V[:, w < floor] ** 2, axis=1) > LOADING])
            return np.asarray(symmetrize((V * np.maximum(w, floor)) @ V.T), dtype=float)

    def _note(self, states: np.ndarray) -> None:
        self.count += 1
        self.touched[states] = True


def floored_inverse(M: FloatArray) -> FloatArray:
    """Inverse of the symmetric part of ``M`` with eigenvalues floored at EIGEN_FLOOR·max."""
    S = np.nan_to_num(symmetrize(M), nan=0.0, posinf=np.finfo(float).max / 4)
    w, V = np.linalg.eigh(S)
    top = max(float(np.max(np.abs(w))), np.finfo(float).tiny)
    w = np.maximum(w, EIGEN_FLOOR * top)
    return np.asarray(symmetrize((V / w) @ V.T), dtype=float)


def undetectable_basis(A: FloatArray, C: FloatArray, tol: float = 1e-9) -> FloatArray:
    """Orthonormal basis of N_d: unobservable by ``C`` and spanned by modes with |λ| ≥ 1.

    The unobservable subspace is the null space of the observability matrix, built here by
    orthonormal Krylov steps (no powers of A, which would overflow for large unstable
    subsystems); N_d is the invariant subspace of A restricted to it for |λ| ≥ 1 − tol
    (ordered real Schur form).

    Returns
    -------
    (n, d) array with orthonormal columns (d = 0 when every non-decaying mode is observed).
    """
    n = A.shape[0]
    observed = np.zeros((n, 0))
    block = C.T
    for _ in range(n):
        if block.size:
            block = block - observed @ (observed.T @ block)
        fresh = _orth(block, tol) if block.size else np.zeros((n, 0))
        if fresh.shape[1] == 0:
            break
        observed = np.hstack([observed, fresh])
        block = A.T @ fresh
    N = null_space(observed.T) if observed.shape[1] else np.eye(n)
    if N.shape[1] == 0:
        return N
    A_uu = N.T @ A @ N
    _, Z, sdim = schur(A_uu, output="real", sort=lambda re, im: np.hypot(re, im) >= 1 - tol)
    return np.asarray(N @ Z[:, :sdim], dtype=float)


def _orth(M: FloatArray, tol: float) -> FloatArray:
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    scale = max(1.0, float(s[0])) if s.size else 1.0
    return U[:, s > tol * scale]


def loading_states(basis: FloatArray) -> BoolArray:
    """States with a non-negligible component in the span of ``basis``."""
    return np.asarray(np.sum(basis**2, axis=1) > LOADING, dtype=bool)


def bound_subspace(P: FloatArray, basis: FloatArray, ceiling: float) -> tuple[FloatArray, bool]:
    """Scale P inside span(basis) so that its largest variance there is at most ``ceiling``.

    D P D with D = I − (1 − s) Π, Π = basis basis'; exact for the part of the state outside
    the (A-invariant, unobserved) subspace (module docstring). Returns (P, whether scaled).
    """
    if basis.shape[1] == 0:
        return P, False
    top = float(np.linalg.eigvalsh(symmetrize(basis.T @ P @ basis))[-1])
    if not top > ceiling:
        return P, False
    s = np.sqrt(ceiling / top)
    D = np.eye(P.shape[0]) - (1.0 - s) * (basis @ basis.T)
    return symmetrize(D @ P @ D), True
