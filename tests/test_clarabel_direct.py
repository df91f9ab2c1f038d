"""clarabel-direct: PP straight into Clarabel, against known answers and the reference methods."""

from __future__ import annotations

import numpy as np
import pytest

from tests.reference_problems import reference_problems
from wsancvx.problem.construction import first_step_problem, relax_infeasible_rows
from wsancvx.problem.result import Status
from wsancvx.scenario import build_scenario, preset
from wsancvx.simulation.noise_free import problem_sequence
from wsancvx.solvers import available_methods, make_method

pytest.importorskip("clarabel")

CONES = ("power", "soc")


@pytest.mark.parametrize("cone", CONES)
@pytest.mark.parametrize("case", reference_problems(), ids=lambda case: case.name)
def test_reference_problems_known_answers(case, cone):
    result = make_method("clarabel-direct", cone=cone).solve(case.problem)
    if not case.feasible:
        assert result.status is Status.INFEASIBLE
        assert list(result.infeasible_rows) == list(case.infeasible_rows)
        return
    assert result.status is Status.OPTIMAL
    assert result.certificate is not None and result.certificate.is_optimal()
    np.testing.assert_allclose(result.u, case.u_star, rtol=1e-5, atol=1e-6)
    if case.lam_delay is not None:
        np.testing.assert_allclose(result.lam_delay, case.lam_delay, rtol=1e-4)


@pytest.mark.parametrize("cone", CONES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paper_first_steps_agree_with_cvxpy_clarabel(seed, cone):
    problem, _ = relax_infeasible_rows(first_step_problem(build_scenario(preset("paper"), seed)))
    reference = make_method("clarabel").solve(problem)
    result = make_method("clarabel-direct", cone=cone).solve(problem)
    assert reference.status is Status.OPTIMAL
    assert result.status is Status.OPTIMAL
    assert result.certificate is not None and result.certificate.is_optimal()
    assert result.max_violation <= 1e-8
    assert result.objective == pytest.approx(reference.objective, rel=1e-7)
    # neither can be below the other's certified lower bound
    assert result.objective >= reference.certificate.lower_bound * (1 - 1e-12)
    assert reference.objective >= result.certificate.lower_bound * (1 - 1e-12)


def test_closed_loop_updates_in_place_and_stays_certified():
    """Along a loop the model is built once per structure and then updated; every step
    agrees with a freshly built model and with lda."""
    problems = [relax_infeasible_rows(p)[0]
                for p in problem_sequence(build_scenario(preset("paper"), 0), 8, "clarabel")]
    reused = make_method("clarabel-direct")
    lda = make_method("lda")
    previous = None
    built = []
    for problem in problems:
        result = reused.solve(problem)
        fresh = make_method("clarabel-direct").solve(problem)
        previous = lda.solve(problem, warm_start=previous)
        built.append(result.extras["built_now"])
        assert result.status is fresh.status
        if result.status is Status.OPTIMAL:
            assert result.objective == pytest.approx(fresh.objective, rel=1e-8)
            assert previous.status is Status.OPTIMAL
            assert result.objective == pytest.approx(previous.objective, rel=1e-7)
    assert built[0] and not all(built)  # at least one step re-used the model


def test_structure_change_rebuilds():
    problem, _ = relax_infeasible_rows(first_step_problem(build_scenario(preset("paper"), 0)))
    method = make_method("clarabel-direct")
    first = method.solve(problem)
    free = method.solve(problem.without_delay())
    again = method.solve(problem)
    assert first.extras["built_now"] and free.extras["built_now"] and again.extras["built_now"]
    assert free.objective <= first.objective * (1 + 1e-9)  # fewer constraints, lower J*
    assert again.objective == pytest.approx(first.objective, rel=1e-9)
    if "qp-clarabel" in available_methods():
        reference = make_method("qp-clarabel").solve(problem.without_delay())
        assert free.objective == pytest.approx(reference.objective, rel=1e-7)


def test_unknown_cone_is_a_config_error():
    from wsancvx.errors import ConfigError

    with pytest.raises(ConfigError, match="cone"):
        make_method("clarabel-direct", cone="exp")
