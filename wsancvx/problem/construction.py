"""From scenario state to PP(k): events (Definition 3.1), Table I's delay model, T_th.

Table I's delay model: actuator j alone would remove the error e_i of POI i in
``t_i^j = k_t d_ij e_i / p_j`` seconds with power ``p_j = k_p u_j²``, and the actuation delay
of POI i is ``𝒢 = Σ_j η_j t_i^j`` over its responsible actuators. Hence the delay row

    Σ_j coef_ij / u_j² + T_d <= T_th,   coef_ij = η_j k_t d_ij e_i / k_p   (b_ij != 0).

The named choices (see :class:`~wsancvx.scenario.ScenarioConfig`): which POIs get a row
(``delay_rows``), how T_th is formed (``threshold_rule``), and how E_res evolves
(``energy_mode``, applied by the closed loop, which passes E_res in).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from wsancvx.problem.primal import DelayRows, PrimalProblem
from wsancvx.scenario import Scenario
from wsancvx.typing import BoolArray, FloatArray


@dataclass
class EventTracker:
    """Events of Definition 3.1 and the set of events still being handled.

    An event occurs in x_i at step k when x_i(k|k) leaves the band [x* - ε, x* + ε] while
    x_i(k-1|k-1) was inside it. The event stays *active* until the estimate is back in the
    band. Before the first step every state counts as inside the band, so a network that
    starts away from x* sees all its events at k = 1 (the paper's Case 1).

    Parameters
    ----------
    x_star
        Requirement x* (n_p).
    band
        Tolerance ε (scalar or n_p).
    """

    x_star: FloatArray
    band: float | FloatArray
    inside: BoolArray = field(init=False)
    active: BoolArray = field(init=False)

    def __post_init__(self) -> None:
        self.x_star = np.asarray(self.x_star, dtype=np.float64)
        self.inside = np.ones(len(self.x_star), dtype=bool)
        self.active = np.zeros(len(self.x_star), dtype=bool)

    def update(self, x_hat: ArrayLike) -> tuple[BoolArray, BoolArray]:
        """Advance one step with the new estimate; return (onset, active) masks."""
        inside_now = np.abs(np.asarray(x_hat) - self.x_star) <= self.band
        onset = self.inside & ~inside_now
        self.active = (self.active | onset) & ~inside_now
        self.inside = inside_now
        return onset, self.active.copy()


def control_error(scenario: Scenario, x_hat: ArrayLike) -> FloatArray:
    """e(k) = x* - x(k|k)."""
    return scenario.x_star - np.asarray(x_hat, dtype=np.float64)


def delay_coefficients(scenario: Scenario, error: FloatArray) -> sparse.csr_array:
    """coef_ij = η_j k_t d_ij e_i / k_p on the support of B (n_p × n_a, CSR); e_i <= 0 gives 0.

    Only the pairs of B's support are measured, so the work is linear in B's non-zeros.
    """
    cfg = scenario.config
    pois, actuators, distance = scenario.responsible_distances()
    positive = np.maximum(error, 0.0)
    values = (cfg.k_t / cfg.k_p) * distance * scenario.eta[actuators] * positive[pois]
    # copies of B's index arrays: eliminate_zeros works in place
    coef = sparse.csr_array((values, scenario.B.indices.copy(), scenario.B.indptr.copy()),
                            shape=scenario.B.shape)
    coef.eliminate_zeros()
    return coef


def delay_threshold(scenario: Scenario, error: FloatArray, rows: NDArray[np.int64],
                    T_d: float | None = None) -> float:
    """T_th of one step by the scenario's ``threshold_rule``.

    ``application``: the configured ``T_th_app``, whatever T_d is (the rule under which a
    measured T_d matters).

    ``table1``: T_th = mean_i max_j k_t d_ij e_i / (k_p ū_j²) + T_d over all POIs and all
    actuators, as Table I prints it. ``responsible``: the mean over the POIs with a delay
    row of the maximum over their responsible actuators.
    """
    cfg = scenario.config
    T_d = cfg.T_d if T_d is None else float(T_d)
    if cfg.threshold_rule == "application":
        return float(cfg.T_th_app)
    positive = np.maximum(error, 0.0)
    full = cfg.k_p * cfg.u_max**2  # every actuator has the same ū
    if cfg.threshold_rule == "table1":
        # max_j of k_t d_ij e_i / (k_p ū²) is at the farthest actuator (e_i >= 0)
        t_far = cfg.k_t * scenario.farthest_actuator_distance() * positive / full
        budget = float(np.mean(t_far))
    else:
        pois, _, distance = scenario.responsible_distances()
        t_resp = cfg.k_t * distance * positive[pois] / full
        worst = np.zeros(scenario.n_p)  # t >= 0, and a POI without actuator has max 0
        np.maximum.at(worst, pois, t_resp)
        budget = float(np.mean(worst[rows])) if len(rows) else 0.0
    return budget + T_d


def delay_row_pois(scenario: Scenario, error: FloatArray, onset: BoolArray,
                   active: BoolArray) -> NDArray[np.int64]:
    """POIs that get a delay row under the scenario's ``delay_rows`` option.

    A row needs a positive error (heaters can only heat) and at least one responsible
    actuator with η_j > 0; other rows would be empty and trivially met.
    """
    mode = scenario.config.delay_rows
    if mode == "none":
        return np.zeros(0, dtype=np.int64)
    chosen = onset if mode == "onset" else active
    B = scenario.B
    working = (scenario.eta[B.indices] > 0).astype(np.int64)
    reachable = np.add.reduceat(np.append(working, 0), B.indptr[:-1]) > 0
    reachable &= np.diff(B.indptr) > 0  # reduceat gives a row's neighbour for an empty row
    return np.flatnonzero(chosen & (error > 0) & reachable).astype(np.int64)


def build_problem(
    scenario: Scenario,
    x_hat: ArrayLike,
    E_res: ArrayLike,
    onset: ArrayLike | None = None,
    active: ArrayLike | None = None,
    A: FloatArray | None = None,
    B: FloatArray | None = None,
    T_d: float | None = None,
) -> PrimalProblem:
    """Form PP(k) from the estimate, the events and the residual energies.

    Parameters
    ----------
    scenario
        The deployment.
    x_hat
        x(k|k).
    E_res
        E_j^r(k) (the closed loop applies the energy mode).
    onset, active
        Event masks from :class:`EventTracker`; when both are omitted every POI outside the
        band counts as an active event with onset now (a first step).
    A, B
        The controller's model (defaults to the scenario's; pass Ã, B̃ for model mismatch).
    T_d
        Communication and computing time of this step (defaults to the scenario's T_d; the
        closed loop passes a measured network time when asked to).
    """
    cfg = scenario.config
    x_hat = np.asarray(x_hat, dtype=np.float64)
    error = control_error(scenario, x_hat)
    if onset is None and active is None:
        outside = np.abs(error) > cfg.band
        onset_mask, active_mask = outside, outside
    else:
        active_mask = np.asarray(active if active is not None else onset, dtype=bool)
        onset_mask = np.asarray(onset if onset is not None else active, dtype=bool)
    A = scenario.A if A is None else A
    B = scenario.B if B is None else B
    rows = delay_row_pois(scenario, error, onset_mask, active_mask)
    delay = None
    if len(rows):
        coef = delay_coefficients(scenario, error)[rows]
        T_d_step = cfg.T_d if T_d is None else float(T_d)
        T_th = delay_threshold(scenario, error, rows, T_d_step)
        delay = DelayRows(coef=coef, T_th=np.full(len(rows), T_th), T_d=T_d_step, poi=rows)
    fields: dict[str, Any] = {
        "A": A, "B": B, "x_hat": x_hat, "x_star": scenario.x_star, "alpha": cfg.alpha,
        "dt": cfg.dt, "k_p": cfg.k_p, "u_min": np.full(scenario.n_a, cfg.u_min),
        "u_max": np.full(scenario.n_a, cfg.u_max),
        "E_res": np.asarray(E_res, dtype=np.float64),
    }
    meta = {"seed": scenario.seed, "n_a": scenario.n_a, "n_p": scenario.n_p}
    if _trusted_parts(scenario, A, B, fields):
        # every step of a loop: the scenario's validated parts are not re-validated
        return PrimalProblem._trusted(delay=delay, meta=meta, **fields)
    return PrimalProblem(delay=delay, meta=meta, **fields)


def _trusted_parts(scenario: Scenario, A: FloatArray, B: FloatArray,
                   fields: dict[str, Any]) -> bool:
    """Whether the constant parts are the scenario's own float arrays (validated when the
    scenario was built) and the per-step arrays have the scenario's sizes; a caller's own
    model (Ã, B̃) or an E_res of another shape goes through the validating constructor."""
    E_res = fields["E_res"]
    x_hat = fields["x_hat"]
    return (A is scenario.A and B is scenario.B and isinstance(E_res, np.ndarray)
            and isinstance(x_hat, np.ndarray) and E_res.shape == (scenario.n_a,)
            and x_hat.shape == (scenario.n_p,) and scenario.B.dtype == np.float64
            and scenario.A.dtype == np.float64 and _validated(scenario))


def _validated(scenario: Scenario) -> bool:
    """Whether the scenario's constant parts passed the constructor's checks once (memoised
    in a small module table of the last scenarios seen, checked by identity; the first step
    of a scenario pays them)."""
    hit = _VALIDATED.get(id(scenario))
    if hit is not None and hit[0] is scenario:
        return True
    cfg = scenario.config
    PrimalProblem(A=scenario.A, B=scenario.B, x_hat=np.zeros(scenario.n_p),
                  x_star=scenario.x_star, alpha=cfg.alpha, dt=cfg.dt, k_p=cfg.k_p,
                  u_min=np.full(scenario.n_a, cfg.u_min), u_max=np.full(scenario.n_a, cfg.u_max),
                  E_res=np.zeros(scenario.n_a))
    if len(_VALIDATED) >= 8:
        _VALIDATED.clear()
    _VALIDATED[id(scenario)] = (scenario,)
    return True


_VALIDATED: dict[int, tuple[Scenario]] = {}


def first_step_problem(scenario: Scenario) -> PrimalProblem:
    """PP(1) of a scenario: x(1|1) = x(0), full batteries, every POI out of band."""
    cfg = scenario.config
    return build_problem(
        scenario, np.full(scenario.n_p, cfg.x0), np.full(scenario.n_a, cfg.E0)
    )


#: Relative room a relaxed row keeps above the smallest achievable delay. At zero margin the
#: row and the energy rows of its actuators bind together (KKT degenerate, solvers accurate
#: only to about the square root of their tolerance); 1e-3 keeps the optimum well-posed.
RELAX_MARGIN = 1e-3


def relax_infeasible_rows(
    problem: PrimalProblem, policy: str = "relax", margin: float = RELAX_MARGIN
) -> tuple[PrimalProblem, list[int]]:
    """Make a PP with unmeetable delay rows solvable, under a named policy.

    Parameters
    ----------
    problem
        The instance.
    policy
        ``"relax"``: raise each infeasible row's T_th to the smallest delay its actuators can
        achieve (outputs at their admissible maximum), times 1 + ``margin`` so that an
        interior remains; ``"drop"``: remove those rows.
    margin
        See :data:`RELAX_MARGIN`.

    Returns
    -------
    problem, relaxed
        The solvable instance and the POI indices of the rows that were changed.
    """
    if policy not in ("relax", "drop"):
        raise ValueError(f"unknown infeasibility policy {policy!r}; use 'relax' or 'drop'")
    feasibility = problem.feasibility()
    if problem.delay is None or not feasibility.infeasible_rows:
        return problem, []
    delay = problem.delay
    bad = ~(feasibility.row_slack >= 0)
    achievable = problem.delay_terms(feasibility.u_cap)
    T_th = delay.T_th.copy()
    if policy == "drop":
        keep = ~bad
    else:
        # A row no admissible output can meet (an actuator with no energy left) is dropped.
        keep = ~(bad & ~np.isfinite(achievable))
        fix = bad & keep
        T_th[fix] = delay.T_d + achievable[fix] * (1.0 + margin)
    rows = DelayRows(coef=delay.coef[keep], T_th=T_th[keep], T_d=delay.T_d, poi=delay.poi[keep])
    return problem.replace(delay=rows if rows.m else None), feasibility.infeasible_rows
