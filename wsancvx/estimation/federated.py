"""Federated Kalman filter of Section IV-B with reset, χ² isolation, and its safeguards.

Measurement vectors z_i^j
    For subsystem i, the readings 𝒵_p of each state p are ordered by sensor index. The j-th
    vector takes the j-th reading of every state that has at least j readings (as in the
    paper's Fig. 3), so h_i = max_p |𝒵_p| local filters run and vector j has
    D(z_i^j) = #{p : |𝒵_p| ≥ j} scalars. R is diagonal over the scalars (each reading has
    its sensor's variance, :func:`wsancvx.scenario.sensing.reading_variances`), so the
    vectors are independent.

Filters
    Each local filter (LF) runs the time update (5)–(6) with u_i(k−1) from its reset values,
    the measurement update (7)–(8) in information form, the master filter (MF) fuses them by
    (9)–(10) and resets them by (11)–(13) with β_i^j = tr(P_i^j)^{-1} / Σ_l tr(P_i^l)^{-1}.
    At k = 0 the LFs start from x0 and P0 / β with β = 1 / h. Inverses use Cholesky
    factors and every covariance is symmetrised.

Robustness (:mod:`wsancvx.estimation.numerics`)
    The covariance of each subsystem's undetectable subspace (modes with |λ| ≥ 1 that no
    reading observes) is held at ``variance_ceiling`` by a congruence that leaves the
    observed part exact; a matrix that is not numerically PD is inverted through floored
    eigenvalues and a covariance still above the ceiling is clamped, each such fallback
    counted in ``EstimateRecord.repairs``. The filter therefore never raises on a step with
    valid input; what it cannot estimate it flags (``diverging_states``).

Unseen states
    A subsystem without readings (h_i = 0) is only predicted; a state without a used reading
    at a step (none in range, all isolated, or missing) has the prediction as its estimate.
    Both are reported in :class:`EstimateRecord` (``unseen_states``).

χ² residual detector
    Innovation r = z − C x(k|k−1) with covariance C P⁻ C' + R. ``chi2_prior="fused"``
    (default) takes P⁻ = β_i^j P_i^j(k|k−1), which equals the MF's prediction covariance (the
    real error covariance of the shared prior); ``"local"`` takes the LF's own, inflated
    P_i^j(k|k−1) (less sensitive). ``chi2_mode="scalar"`` (default) tests every scalar
    against χ²₁ at level α; ``"vector"`` tests the LF's vector against χ²_D and, while it
    fails, isolates the scalar with the largest normalised residual and tests the rest again.
    Isolated scalars are left out of (7)–(8). α is the false-alarm rate per test. An
    isolated reading comes back only when it passes its test *and* is self-consistent
    (:mod:`wsancvx.estimation.readmission`).

Block storage
    The covariance is kept per independent block of the estimation coupling
    (:mod:`wsancvx.estimation.blocks`: POIs joined through A, shared sensors and shared
    actuators) and reported as a :class:`~wsancvx.estimation.blocks.BlockCovariance`; no
    n_p × n_p matrix and no dense measurement matrix is formed, so memory grows with the
    blocks, not with the network.

Missing readings
    NaN entries of z (lost packets) and readings whose sensor has no working actuator are
    dropped before the update; z = 0 (the paper's fault model) is left to the χ² detector.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from scipy import sparse

from wsancvx.errors import ConfigError, EstimationError
from wsancvx.estimation.blocks import BlockCovariance, as_dense, estimation_blocks
from wsancvx.estimation.numerics import (
    VARIANCE_CEILING,
    Repairs,
    bound_subspace,
    inv_pd,
    loading_states,
    symmetrize,
    undetectable_basis,
)
from wsancvx.estimation.readmission import (
    Readmission,
    check_alpha,
    chi2_threshold,
    scalar_outliers,
    shadow_passes,
    vector_outliers,
)
from wsancvx.scenario.deployment import Scenario, Subsystem
from wsancvx.scenario.sensing import reading_variances
from wsancvx.scenario.topology import MessageCounts, Topology, build_topology
from wsancvx.typing import BoolArray, FloatArray, IntArray

Chi2Mode = Literal["scalar", "vector"]
Chi2Prior = Literal["fused", "local"]

__all__ = [
    "EstimateRecord", "Estimator", "FederatedKF", "Readmission", "check_alpha",
    "check_ceiling", "check_inputs", "chi2_threshold", "information_update",
    "initial_conditions", "inv_pd", "measurement_vectors", "scalar_outliers", "symmetrize",
    "time_update", "trace_betas", "vector_outliers",
]

_EMPTY = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class EstimateRecord:
    """What one estimator step returns (the same for every estimator).

    Attributes
    ----------
    k
        Step index (1 for the first call of ``step``).
    x_hat, P
        x(k|k) (n_p) and its error covariance: n_p × n_p, as a dense array (centralized
        filters) or a :class:`~wsancvx.estimation.blocks.BlockCovariance` (the federated
        filter; ``np.asarray`` gives the dense matrix on small networks).
    x_pred
        x(k|k−1).
    isolated
        Indices into z of the readings the χ² detector isolated.
    missing
        Indices into z of readings not used because they were NaN or had no actuator.
    unseen_states
        States without any used reading at this step (their estimate is the prediction).
    n_used
        Readings used in the measurement update.
    local_filters
        h_i per subsystem (a centralized filter reports one filter).
    messages
        Packets of the step, where the estimator knows its topology.
    diverging_states
        The divergence detector: states whose error variance grows without bound (they load
        on a mode with |λ| ≥ 1 that no reading observes; their variance is held at the
        ceiling) and states touched by a numerical repair at this step.
    inconsistent_states
        States with a reading isolated at three or more consecutive steps (a faulty sensor,
        or an estimate out of step with the data).
    repairs
        Numerical fallbacks of this step (floored eigen-inverse, eigenvalue clamp); 0 in
        normal operation.
    """

    k: int
    x_hat: FloatArray
    P: FloatArray | BlockCovariance
    x_pred: FloatArray
    isolated: IntArray
    missing: IntArray
    unseen_states: IntArray
    n_used: int
    local_filters: IntArray
    messages: MessageCounts | None = field(default=None, repr=False)
    diverging_states: IntArray = field(default_factory=lambda: _EMPTY.copy())
    inconsistent_states: IntArray = field(default_factory=lambda: _EMPTY.copy())
    repairs: int = 0


class Estimator(Protocol):
    """The interface the simulator uses to swap estimators by name."""

    name: str

    @property
    def x_hat(self) -> FloatArray:
        """Current x(k|k)."""
        ...

    @property
    def P(self) -> FloatArray | BlockCovariance:
        """Current error covariance."""
        ...

    def step(self, z: FloatArray, u_prev: FloatArray) -> EstimateRecord:
        """Advance one step with readings z(k) and the previous input u(k−1)."""
        ...


# ---------------------------------------------------------------- helpers


def trace_betas(covariances: Sequence[FloatArray]) -> FloatArray:
    """Information-sharing factors β^j = tr(P^j)⁻¹ / Σ_l tr(P^l)⁻¹ (the paper's rule)."""
    inv_traces = np.array([1.0 / np.trace(P) for P in covariances])
    return np.asarray(inv_traces / inv_traces.sum(), dtype=float)


def check_ceiling(variance_ceiling: float) -> float:
    """Validate the variance ceiling."""
    value = float(variance_ceiling)
    if not (np.isfinite(value) and value > 0):
        raise ConfigError("variance_ceiling", f"must be finite and positive, got {value}")
    return value


def initial_mean(scenario: Scenario, x0: FloatArray | float | None) -> FloatArray:
    """x0 (default Table I's x(0); a scalar is broadcast), validated."""
    n = scenario.n_p
    x = np.full(n, scenario.config.x0) if x0 is None else np.broadcast_to(
        np.asarray(x0, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(x)):
        raise ConfigError("x0", "must be finite")
    return x


def initial_conditions(
    scenario: Scenario, x0: FloatArray | float | None, P0: FloatArray | float | None
) -> tuple[FloatArray, FloatArray]:
    """x0 (default Table I's x(0)) and P0 (default I; a scalar means P0 · I), validated."""
    n = scenario.n_p
    if P0 is None or np.ndim(P0) == 0:
        P = (1.0 if P0 is None else float(P0)) * np.eye(n)  # type: ignore[arg-type]
    else:
        P = np.asarray(P0, dtype=float)
    if P.shape != (n, n):
        raise ConfigError("P0", f"must be {n} × {n}, got {P.shape}")
    x = initial_mean(scenario, x0)
    inv_pd(P, "P0")  # raises unless PD
    return x, symmetrize(P)


def reading_coefficients(scenario: Scenario, pairs: tuple[IntArray, IntArray] | None = None
                         ) -> FloatArray:
    """c_p^j of each scalar reading (``measurement_pairs`` order), from a dense or sparse C."""
    sensors, pois = scenario.measurement_pairs() if pairs is None else pairs
    C = scenario.C
    if sparse.issparse(C):
        return np.asarray(sparse.csr_array(C)[sensors, pois], dtype=float).ravel()
    return np.asarray(C[sensors, pois], dtype=float)


def check_inputs(scenario: Scenario, z: FloatArray, u_prev: FloatArray,
                 m: int) -> tuple[FloatArray, FloatArray]:
    """Shape checks of one step's inputs (a non-finite reading counts as missing)."""
    z = np.asarray(z, dtype=float)
    u = np.asarray(u_prev, dtype=float)
    if z.shape != (m,):
        raise EstimationError("z", f"expected {m} readings (measurement_pairs order), got "
                              f"shape {z.shape}")
    if u.shape != (scenario.n_a,):
        raise EstimationError("u_prev", f"expected shape ({scenario.n_a},), got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise EstimationError("u_prev", "must be finite")
    return z, u


def reading_states(scenario: Scenario, readings: BoolArray) -> IntArray:
    """States measured by the flagged readings."""
    _, pois = scenario.measurement_pairs()
    return np.unique(pois[readings]).astype(np.int64)


# ---------------------------------------------------------------- federated KF


def time_update(x: FloatArray, P: FloatArray, A: FloatArray, Bu: FloatArray,
                Q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Equations (5)–(6): x⁻ = A x + B u, P⁻ = A P A' + Q."""
    return A @ x + Bu, symmetrize(A @ P @ A.T + Q)


def information_update(x_pred: FloatArray, P_pred: FloatArray, C: FloatArray, z: FloatArray,
                       r_var: float | FloatArray, repairs: Repairs | None = None,
                       states: IntArray | None = None
                       ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Equations (7)–(8) with R = diag(r_var) (a scalar means r_var I).

    Returns x(k|k), P(k|k) and P(k|k)⁻¹. Without ``repairs`` a matrix that is not PD
    raises :class:`EstimationError`; with it the floored fallback is used and counted
    against ``states`` (the global indices of the rows of P).
    """
    r = np.broadcast_to(np.asarray(r_var, dtype=float), (C.shape[0],))
    if repairs is None:
        Y_pred = inv_pd(P_pred, "local prediction covariance")
        Y = symmetrize(Y_pred + (C.T / r) @ C)
        P = inv_pd(Y, "local information")
    else:
        where = np.arange(len(x_pred)) if states is None else states
        Y_pred = repairs.inv_pd(P_pred, where)
        Y = symmetrize(Y_pred + (C.T / r) @ C)
        P = repairs.inv_pd(Y, where)
    return P @ (Y_pred @ x_pred + (C.T / r) @ z), P, Y


def readings_by_state(scenario: Scenario, pairs: tuple[IntArray, IntArray] | None = None
                      ) -> tuple[IntArray, IntArray]:
    """Readings grouped by state: ``order[starts[p]:starts[p + 1]]`` are the indices into z
    of the readings of state p, ordered by sensor index (one sort for the whole network).
    ``pairs`` is ``scenario.measurement_pairs()`` when the caller has it."""
    sensors, pois = scenario.measurement_pairs() if pairs is None else pairs
    order = np.lexsort((sensors, pois)).astype(np.int64)
    starts = np.searchsorted(pois[order], np.arange(scenario.n_p + 1)).astype(np.int64)
    return order, starts


def measurement_vectors(scenario: Scenario, subsystem: Subsystem,
                        groups: tuple[IntArray, IntArray] | None = None) -> list[IntArray]:
    """Indices into z of the vectors z_i^1..z_i^h (see the module docstring).

    ``groups`` is :func:`readings_by_state` of the scenario (computed when omitted; pass it
    when calling for every subsystem).
    """
    order, starts = readings_by_state(scenario) if groups is None else groups
    per_state = [order[starts[p]:starts[p + 1]] for p in subsystem.states]
    h = max((len(idx) for idx in per_state), default=0)
    return [
        np.array([idx[j] for idx in per_state if len(idx) > j], dtype=np.int64)
        for j in range(h)
    ]


@dataclass
class _LocalFilter:
    """Static data and reset state of one LF."""

    index: IntArray  # indices into z
    C: FloatArray  # D(z^j) × D(x_i)
    r: FloatArray  # noise variance of each scalar of z^j
    x: FloatArray
    P: FloatArray
    Q: FloatArray
    beta: float


@dataclass
class _LocalResult:
    x: FloatArray
    P: FloatArray
    Y: FloatArray
    used: BoolArray
    isolated: BoolArray


@dataclass
class _SubsystemFilter:
    sub: Subsystem
    A: FloatArray  # dense A_i and B_i (the scenario may store sparse matrices)
    B: FloatArray
    Q: FloatArray
    x: FloatArray
    P: FloatArray
    lfs: list[_LocalFilter]
    undetectable: FloatArray  # orthonormal basis of N_d (subsystem coordinates)


@dataclass
class _Step:
    """Scratch of one step: what the subsystems report back."""

    z: FloatArray
    available: BoolArray
    used: BoolArray
    isolated: BoolArray
    repairs: Repairs


class _BlockMap:
    """Which subsystem filters make up each estimation block, and where they sit in it."""

    def __init__(self, scenario: Scenario, filters: Sequence[_SubsystemFilter]) -> None:
        self.n = scenario.n_p
        self.states = estimation_blocks(scenario)
        block_of = np.empty(self.n, dtype=np.int64)
        position = np.empty(self.n, dtype=np.int64)
        for b, states in enumerate(self.states):
            block_of[states] = b
            position[states] = np.arange(len(states))
        self.members: list[list[tuple[_SubsystemFilter, IntArray]]] = [[] for _ in self.states]
        for filt in filters:
            blocks = np.unique(block_of[filt.sub.states])
            if len(blocks) != 1:  # cannot happen: blocks are unions of subsystems
                raise EstimationError("blocks", f"subsystem {filt.sub.index} spans blocks "
                                      f"{blocks.tolist()}")
            self.members[int(blocks[0])].append((filt, position[filt.sub.states]))

    def covariance(self) -> BlockCovariance:
        """The current covariance of every block (subsystems of one block are independent:
        their cross terms are 0)."""
        out = []
        for states, members in zip(self.states, self.members, strict=True):
            if len(members) == 1 and np.array_equal(members[0][1], np.arange(len(states))):
                out.append(members[0][0].P.copy())
                continue
            P = np.zeros((len(states), len(states)))
            for filt, where in members:
                P[np.ix_(where, where)] = filt.P
            out.append(P)
        return BlockCovariance(self.n, self.states, tuple(out))


class FederatedKF:
    """The paper's FKF with reset, one MF per subsystem (Algorithm 1).

    Parameters
    ----------
    scenario
        The deployment.
    topology
        Partition and heads (built with :func:`build_topology` when omitted); readings whose
        sensor has no working actuator are dropped, and its message counts are reported.
    x0, P0
        Initial estimate (default Table I's x(0)) and covariance (default I). P0 must be
        block diagonal over the subsystems, as the subsystems are estimated independently.
    chi2_alpha
        False-alarm rate of each χ² test.
    isolate
        Whether the χ² detector isolates readings (off: every reading is used).
    chi2_mode, chi2_prior
        See the module docstring.
    readmit_growth
        Variance growth of the lock-out escape (:mod:`wsancvx.estimation.readmission`).
    variance_ceiling
        Largest error variance kept on an undetectable subspace (°C²; module docstring).
    """

    name = "fkf"

    def __init__(
        self,
        scenario: Scenario,
        topology: Topology | None = None,
        x0: FloatArray | float | None = None,
        P0: FloatArray | float | None = None,
        chi2_alpha: float = 0.01,
        isolate: bool = True,
        chi2_mode: Chi2Mode = "scalar",
        chi2_prior: Chi2Prior = "fused",
        readmit_growth: float | None = 4.0,
        variance_ceiling: float = VARIANCE_CEILING,
    ) -> None:
        if chi2_mode not in ("scalar", "vector"):
            raise ConfigError("chi2_mode", f"{chi2_mode!r} is not one of scalar, vector")
        if chi2_prior not in ("fused", "local"):
            raise ConfigError("chi2_prior", f"{chi2_prior!r} is not one of fused, local")
        self.scenario = scenario
        self.topology = topology if topology is not None else build_topology(scenario)
        self.chi2_alpha = check_alpha(chi2_alpha)
        self.isolate = isolate
        self.chi2_mode: Chi2Mode = chi2_mode
        self.chi2_prior: Chi2Prior = chi2_prior
        self.variance_ceiling = check_ceiling(variance_ceiling)
        self.r = reading_variances(scenario)
        x, subsystem_P0 = self._initial_state(x0, P0)
        sensors, pois = scenario.measurement_pairs()
        self._m = len(pois)
        self._pois = pois
        self._coef = reading_coefficients(scenario, (sensors, pois))
        self._orphan = self.topology.owner[sensors] < 0
        self._readmission = Readmission(self._m, readmit_growth)
        groups = readings_by_state(scenario, (sensors, pois))
        self._position = np.empty(scenario.n_p, dtype=np.int64)  # state -> place in its sub
        for sub in scenario.subsystems:
            self._position[sub.states] = np.arange(len(sub.states))
        self._filters = [self._make_filter(sub, x, subsystem_P0(sub.states), groups)
                         for sub in scenario.subsystems]
        self._blocks = _BlockMap(scenario, self._filters)
        self._diverging = np.zeros(scenario.n_p, dtype=bool)
        for filt in self._filters:
            self._diverging[filt.sub.states] = loading_states(filt.undetectable)
        self._x, self._k = x, 0
        self._P = self._blocks.covariance()

    def _initial_state(self, x0: FloatArray | float | None, P0: FloatArray | float | None
                       ) -> tuple[FloatArray, Callable[[IntArray], FloatArray]]:
        """x(0) and the P(0) block of a set of states (no n_p × n_p matrix for a scalar P0)."""
        sc = self.scenario
        if P0 is not None and np.ndim(P0) != 0:
            x, P = initial_conditions(sc, x0, P0)  # a full matrix given: validate it whole
            self._check_block_diagonal(P)
            return x, lambda states: P[np.ix_(states, states)].copy()
        scale = 1.0 if P0 is None else float(P0)  # type: ignore[arg-type]
        inv_pd(scale * np.eye(1), "P0")  # raises unless positive
        return initial_mean(sc, x0), lambda states: scale * np.eye(len(states))

    def _check_block_diagonal(self, P: FloatArray) -> None:
        sub_of = self.scenario.subsystem_of_state()
        rows, cols = np.nonzero(P)
        if np.any(sub_of[rows] != sub_of[cols]):
            raise ConfigError("P0", "must be block diagonal over the subsystems")

    def _make_filter(self, sub: Subsystem, x: FloatArray, P_i: FloatArray,
                     groups: tuple[IntArray, IntArray]) -> _SubsystemFilter:
        states = sub.states
        A_i = as_dense(sub.A)
        Q = self.scenario.config.q_var * np.eye(len(states))
        x_i = x[states].copy()
        vectors = measurement_vectors(self.scenario, sub, groups)
        beta = 1.0 / max(len(vectors), 1)
        lfs = [
            _LocalFilter(index=idx, C=self._rows(idx, len(states)), r=self.r[idx],
                         x=x_i.copy(), P=P_i / beta, Q=Q / beta, beta=beta)
            for idx in vectors
        ]
        # N_d with every reading the subsystem can get (readings of orphaned sensors too:
        # the subspace is a property of the deployment, not of one step's losses).
        rows = np.concatenate(vectors) if vectors else np.zeros(0, dtype=np.int64)
        basis = undetectable_basis(A_i, self._rows(rows, len(states)))
        return _SubsystemFilter(sub=sub, A=A_i, B=as_dense(sub.B), Q=Q, x=x_i, P=P_i,
                                lfs=lfs, undetectable=basis)

    def _rows(self, readings: IntArray, n_states: int) -> FloatArray:
        """Measurement rows of ``readings`` in subsystem coordinates (one non-zero each)."""
        C = np.zeros((len(readings), n_states))
        C[np.arange(len(readings)), self._position[self._pois[readings]]] = self._coef[readings]
        return C

    @property
    def x_hat(self) -> FloatArray:
        """Current x(k|k) (copy)."""
        return self._x.copy()

    @property
    def P(self) -> BlockCovariance:
        """Current error covariance, one dense block per independent block (read-only
        copy)."""
        return self._P

    @property
    def blocks(self) -> tuple[IntArray, ...]:
        """The independent estimation blocks (:func:`estimation_blocks`)."""
        return self._blocks.states

    @property
    def local_filters(self) -> IntArray:
        """h_i per subsystem."""
        return np.array([len(f.lfs) for f in self._filters], dtype=np.int64)

    def step(self, z: FloatArray, u_prev: FloatArray) -> EstimateRecord:
        """One round of Algorithm 1 for every subsystem.

        Parameters
        ----------
        z
            Readings z(k) in the order of ``measurement_pairs`` (NaN: missing).
        u_prev
            Outputs u(k−1) of all actuators.
        """
        z, u = check_inputs(self.scenario, z, u_prev, self._m)
        n = self.scenario.n_p
        work = _Step(z=z, available=np.isfinite(z) & ~self._orphan,
                     used=np.zeros(self._m, dtype=bool), isolated=np.zeros(self._m, dtype=bool),
                     repairs=Repairs(n))
        x_pred, x_new = np.empty(n), np.empty(n)
        for filt in self._filters:
            states = filt.sub.states
            Bu = filt.B @ u[filt.sub.actuators]
            x_pred[states] = filt.A @ filt.x + Bu
            self._step_subsystem(filt, Bu, work)
            x_new[states] = filt.x
        self._x, self._P, self._k = x_new, self._blocks.covariance(), self._k + 1
        seen = np.zeros(n, dtype=bool)
        seen[self._pois[work.used]] = True  # every reading has a non-zero coefficient
        return EstimateRecord(
            k=self._k, x_hat=x_new.copy(), P=self._P, x_pred=x_pred,
            isolated=np.flatnonzero(work.isolated), missing=np.flatnonzero(~work.available),
            unseen_states=np.flatnonzero(~seen), n_used=int(work.used.sum()),
            local_filters=self.local_filters, messages=self.topology.messages,
            diverging_states=np.flatnonzero(self._diverging | work.repairs.touched),
            inconsistent_states=np.unique(self._pois[self._readmission.persistent()]),
            repairs=work.repairs.count,
        )

    def _step_subsystem(self, filt: _SubsystemFilter, Bu: FloatArray, work: _Step) -> None:
        A = filt.A
        if not filt.lfs:  # nobody sees these states: prediction only
            x, P = time_update(filt.x, filt.P, A, Bu, filt.Q)
            filt.x, filt.P = x, self._bound(filt, P, work.repairs)
            return
        x, P, betas = self._fuse(filt, Bu, work)
        P = self._bound(filt, P, work.repairs)
        # Reset, (11)–(13).
        for lf, beta in zip(filt.lfs, betas, strict=True):
            lf.x, lf.P, lf.Q, lf.beta = x.copy(), P / beta, filt.Q / beta, float(beta)
        filt.x, filt.P = x, P

    def _fuse(self, filt: _SubsystemFilter, Bu: FloatArray,
              work: _Step) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The LFs' updates and the master filter (9)–(10); returns x, P and the β's."""
        results = [self._local_update(filt, lf, Bu, work) for lf in filt.lfs]
        for lf, res in zip(filt.lfs, results, strict=True):
            work.used[lf.index[res.used]] = True
            work.isolated[lf.index[res.isolated]] = True
        Y = symmetrize(sum((r.Y for r in results), np.zeros_like(filt.A)))
        P = work.repairs.inv_pd(Y, filt.sub.states)
        x = P @ sum((r.Y @ r.x for r in results), np.zeros(len(filt.x)))
        return x, P, trace_betas([r.P for r in results])

    def _bound(self, filt: _SubsystemFilter, P: FloatArray, repairs: Repairs) -> FloatArray:
        """Hold the undetectable variance at the ceiling; clamp what still exceeds it."""
        P, _ = bound_subspace(P, filt.undetectable, self.variance_ceiling)
        return repairs.clamp(P, self.variance_ceiling, filt.sub.states)

    def _local_update(self, filt: _SubsystemFilter, lf: _LocalFilter, Bu: FloatArray,
                      work: _Step) -> _LocalResult:
        A = filt.A
        x_pred, P_pred = time_update(lf.x, lf.P, A, Bu, lf.Q)
        z_j, ok = work.z[lf.index], work.available[lf.index]
        outlier = np.zeros(len(z_j), dtype=bool)
        keep = ok.copy()
        if self.isolate and ok.any():
            fused = lf.beta * P_pred  # = the MF's prediction covariance
            prior = fused if self.chi2_prior == "fused" else P_pred
            C_ok, tested, r_ok = lf.C[ok], lf.index[ok], lf.r[ok]
            flagged = self._detect(z_j[ok] - C_ok @ x_pred, C_ok, prior, r_ok)
            variance = np.einsum("ij,jk,ik->i", C_ok, fused, C_ok) + r_ok
            consistent = self._self_consistent(filt, Bu, C_ok, tested, z_j[ok], r_ok)
            flagged = self._readmission.gate(tested, flagged, variance, consistent, z_j[ok],
                                             r_ok)
            self._readmission.record(tested, flagged, variance, z_j[ok], lf.index[~ok])
            outlier[ok] = flagged
            keep = ok & ~outlier
        x, P, Y = information_update(x_pred, P_pred, lf.C[keep], z_j[keep], lf.r[keep],
                                     work.repairs, filt.sub.states)
        return _LocalResult(x=x, P=P, Y=Y, used=keep, isolated=outlier)

    def _self_consistent(self, filt: _SubsystemFilter, Bu: FloatArray, C: FloatArray,
                         tested: IntArray, z: FloatArray, r: FloatArray) -> BoolArray:
        """Shadow test of the readings isolated at the previous step (others: True)."""
        out = np.ones(len(tested), dtype=bool)
        pending = self._readmission.pending(tested)
        if pending.any():
            out[pending] = shadow_passes(
                filt.x, filt.P, filt.A, Bu, filt.Q, C[pending],
                self._readmission.previous(tested[pending]), z[pending], r[pending],
                self.chi2_alpha)
        return out

    def _detect(self, residual: FloatArray, C: FloatArray, prior: FloatArray,
                r: FloatArray) -> BoolArray:
        if self.chi2_mode == "scalar":
            variance = np.einsum("ij,jk,ik->i", C, prior, C) + r
            return scalar_outliers(residual, variance, self.chi2_alpha)
        S = symmetrize(C @ prior @ C.T) + np.diag(r)
        return vector_outliers(residual, S, self.chi2_alpha)
