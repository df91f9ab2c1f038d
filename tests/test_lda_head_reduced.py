"""The head's ``reduced`` solver and the active-set QP on the unbound rows.

``reduced`` fills the dual Hessian's columns only as the head's QP reads them, and the QP
(:func:`~wsancvx.solvers.lda.kernel._nnqp_columns`, also behind ``dense``'s ``_nnqp``)
solves only on its unbound rows. The terms it skips are exact zeros, so ``reduced`` must
reproduce ``dense`` to the last bit: same outputs, multipliers, iterations and ledger, on
dense and sparse instances, on lossless and lossy links.
"""

from __future__ import annotations

import numpy as np
import pytest

import wsancvx.solvers.lda.kernel as kernel
from wsancvx.problem import PrimalProblem
from wsancvx.problem.construction import first_step_problem, relax_infeasible_rows
from wsancvx.problem.result import SolveResult, Status
from wsancvx.scenario import build_scenario, preset
from wsancvx.simulation.noise_free import problem_sequence
from wsancvx.solvers import make_method

CERTIFIED = 1e-9  # the stopping rule's gap and violation (the shared certificate's too)


def _dense(n: int) -> PrimalProblem:
    """The first step of the dense family: one connected subsystem of n actuators."""
    config = preset("paper", roi=60, r_x=8, n_a=n, n_p=n, n_s=3 * n)
    return relax_infeasible_rows(first_step_problem(build_scenario(config, 0)))[0]


def _assert_identical(reduced: SolveResult, dense: SolveResult) -> None:
    """Both certified, and the same run: outputs, multipliers, iterations, ledger."""
    for result in (reduced, dense):
        assert result.status is Status.OPTIMAL, result.message
        assert result.certificate is not None
        assert result.certificate.gap_bound <= 10 * CERTIFIED
        assert result.max_violation is not None and result.max_violation <= 10 * CERTIFIED
    np.testing.assert_array_equal(np.asarray(reduced.u), np.asarray(dense.u))
    np.testing.assert_array_equal(np.asarray(reduced.lam_delay), np.asarray(dense.lam_delay))
    assert reduced.objective == dense.objective
    assert reduced.iterations == dense.iterations
    assert reduced.messages == dense.messages
    assert reduced.extras["ledger"] == dense.extras["ledger"]


@pytest.mark.parametrize(("n", "loss"), [(40, 0.0), (100, 0.0), (40, 0.2)])
def test_reduced_is_the_dense_head_on_dense_subsystems(n, loss):
    problem = _dense(n)
    dense = make_method("lda", head_solver="dense", loss=loss, seed=3).solve(problem)
    reduced = make_method("lda", head_solver="reduced", loss=loss, seed=3).solve(problem)
    assert dense.extras["subsystems"] == 1  # one connected subsystem: the head does it all
    _assert_identical(reduced, dense)


@pytest.mark.parametrize("loss", [0.0, 0.3])
def test_reduced_follows_the_dense_head_along_the_paper_loop(loss):
    scenario = build_scenario(preset("paper"), 0)
    problems = [relax_infeasible_rows(p)[0] for p in problem_sequence(scenario, 6)]
    dense = make_method("lda", head_solver="dense", loss=loss, seed=1)
    reduced = make_method("lda", head_solver="reduced", loss=loss, seed=1)
    last_dense = last_reduced = None
    for problem in problems:
        last_dense = dense.solve(problem, warm_start=last_dense)
        last_reduced = reduced.solve(problem, warm_start=last_reduced)
        assert last_dense.extras["subsystems"] > 1  # sparse: many small subsystems
        _assert_identical(last_reduced, last_dense)


def _reference_nnqp(Q: np.ndarray, g: np.ndarray, lb: np.ndarray, max_iter: int,
                    qp_tol: float) -> np.ndarray:
    """The active-set rule on the full system, as the head ran it before (NumPy)."""
    m = len(g)
    bound = (lb >= 0) & (g <= 0)
    tiny = qp_tol * max(1.0, float(np.max(np.abs(g))))
    d = lb.copy()
    for _ in range(max_iter):
        Qt, rhs = np.zeros((m, m)), np.empty(m)
        for i in range(m):
            if bound[i]:
                Qt[i, i], rhs[i] = 1.0, lb[i]
            else:
                rhs[i] = g[i] - Q[i, bound] @ lb[bound]
                Qt[i, ~bound] = Q[i, ~bound]
        d = np.linalg.solve(Qt, rhs)
        below = ~bound & (d < lb - tiny)
        if below.any():
            bound |= below
            continue
        release = bound & (g - Q @ d > tiny)
        if not release.any():
            break
        bound &= ~release
    return np.maximum(d, lb)


def _random_qp(seed: int, m: int, f: int) -> tuple[np.ndarray, ...]:
    """A low-rank-plus-ridge Q = J X + diag(reg) (X = H⁻¹ J'), g and lb = -λ."""
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(m, f))
    A = rng.normal(size=(f, f))
    X = np.linalg.solve(A @ A.T + f * np.eye(f), J.T)
    reg = rng.uniform(1e-3, 1e-1, m)
    g = rng.normal(size=m)
    lb = -np.where(rng.random(m) < 0.5, rng.uniform(0, 1, m), 0.0)
    return J, X, reg, g, lb


def _qp_work(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The QP's work space for m rows (floats, bound flags, indices)."""
    return (np.empty(kernel._qp_work_size(m)), np.empty(m, dtype=bool),
            np.empty(2 * m, dtype=np.int64))


@pytest.mark.parametrize("seed", range(6))
def test_unbound_row_qp_matches_the_full_system_rule_and_its_kkt(seed):
    m, f = 30, 12
    J, X, reg, g, lb = _random_qp(seed, m, f)
    Q = J @ X + np.diag(reg)
    max_iter = 2 * m + 3
    d = kernel._nnqp(Q, g, lb, max_iter, 1e-13, *_qp_work(m)).copy()
    np.testing.assert_allclose(d, _reference_nnqp(Q, g, lb, max_iter, 1e-13), rtol=1e-9,
                               atol=1e-12)
    # the columns filled on demand from the factors give the same d
    held = np.zeros(m, dtype=bool)
    lazy = kernel._nnqp_columns(np.full((m, m), np.nan), held, J, X, reg, g, lb, max_iter,
                                1e-13, *_qp_work(m))
    np.testing.assert_allclose(lazy, d, rtol=1e-12, atol=1e-14)
    # Karush–Kuhn–Tucker: feasible, stationary where free, no release where bound
    reduced_grad = g - (J @ X + np.diag(reg)) @ d
    tol = 1e-8 * max(1.0, float(np.max(np.abs(g))))
    assert np.all(d >= lb)
    free = d > lb + 1e-12
    assert np.all(np.abs(reduced_grad[free]) <= tol)
    assert np.all(reduced_grad[~free] <= tol)


def test_head_clock_times_the_dual_steps_only_when_asked():
    problem = _dense(40)
    quiet = make_method("lda")
    timed = make_method("lda")
    timed.settings = timed.settings._replace(time_head=1)
    kernel.HEAD_CLOCK[:] = 0.0
    plain = quiet.solve(problem)
    assert kernel.HEAD_CLOCK[1] == 0.0
    clocked = timed.solve(problem)
    assert plain.iterations is not None
    # one dual step per outer iteration after the first
    assert kernel.HEAD_CLOCK[1] == plain.iterations["outer"] - 1
    assert 0.0 < kernel.HEAD_CLOCK[0] < clocked.solve_time_s
    np.testing.assert_array_equal(np.asarray(clocked.u), np.asarray(plain.u))
