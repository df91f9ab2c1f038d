"""A noise-free, perfectly informed closed loop that yields the sequence PP(1), PP(2), ...

It gives benchmarks, the comparison harness and ``wsancvx export-instance --step K``
realistic later-step instances (partial events, depleted batteries) without the full
simulator: x(k|k) = x(k), no process noise, the scenario's energy mode, and infeasible delay
rows relaxed by :func:`~wsancvx.problem.construction.relax_infeasible_rows` before solving (the raw,
possibly infeasible, PP(k) is what is yielded). Its plant step and battery bookkeeping are
the simulator's (:mod:`wsancvx.simulation.plant`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from wsancvx.errors import ConfigError
from wsancvx.problem import PrimalProblem
from wsancvx.problem.construction import EventTracker, build_problem, relax_infeasible_rows
from wsancvx.scenario import Scenario
from wsancvx.simulation.plant import deplete, plant_step
from wsancvx.solvers import make_method


def problem_sequence(
    scenario: Scenario, steps: int, method: str = "clarabel", policy: str = "relax"
) -> Iterator[PrimalProblem]:
    """Yield PP(k) for k = 1..steps along the noise-free loop controlled by ``method``."""
    cfg = scenario.config
    solver = make_method(method)
    x = np.full(scenario.n_p, cfg.x0)
    energy = np.full(scenario.n_a, cfg.E0)
    tracker = EventTracker(scenario.x_star, cfg.band)
    previous = None
    for k in range(1, steps + 1):
        onset, active = tracker.update(x)
        problem = build_problem(scenario, x, energy, onset, active)
        yield problem
        if k == steps:  # nothing follows the last instance: do not solve it
            return
        solvable, _ = relax_infeasible_rows(problem, policy)
        result = solver.solve(solvable, warm_start=previous)
        u = result.u if result.u is not None else np.zeros(scenario.n_a)
        previous = result if result.u is not None else None
        if cfg.energy_mode == "battery":
            energy = deplete(energy, problem.energy_weight * u**2)
        x = plant_step(scenario, x, u)


def problem_at_step(scenario: Scenario, step: int, method: str = "clarabel") -> PrimalProblem:
    """PP(step) of the noise-free loop (step 1 is the first control step)."""
    if step < 1:
        raise ConfigError("step", "must be >= 1")
    *_, last = problem_sequence(scenario, step, method)
    return last
