"""Scenario deployment, Table I matrices, presets, decomposition, builder choices."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from wsancvx.errors import ConfigError
from wsancvx.problem import DelayRows
from wsancvx.problem.construction import (
    EventTracker,
    build_problem,
    delay_coefficients,
    first_step_problem,
    relax_infeasible_rows,
)
from wsancvx.scenario import ScenarioConfig, build_scenario, decompose, preset, system_matrices


def test_defaults_are_table_one():
    cfg = ScenarioConfig()
    assert (cfg.n_a, cfg.n_s, cfg.n_p, cfg.roi) == (30, 100, 30, 150.0)
    assert (cfg.r_x, cfg.r_a, cfg.r_s, cfg.alpha, cfg.T_d, cfg.dt) == (2, 20, 5, 200, 2, 0.5)
    assert (cfg.x_star, cfg.band, cfg.x0, cfg.q_var, cfg.r_var) == (25, 0.5, 0, 0.1, 0.5)
    assert (cfg.k_p, cfg.u_min, cfg.u_max, cfg.E0, cfg.k_t, cfg.eta_max) == (1, 0, 50, 1000, 2, 0.2)


def test_matrices_follow_table_one_on_a_hand_made_layout():
    cfg = ScenarioConfig(n_a=1, n_s=1, n_p=2)
    poi = np.array([[0.0, 0.0], [1.0, 0.0]])
    A, B, C = system_matrices(cfg, poi, np.array([[0.0, 4.0]]), np.array([[10.0, 0.0]]))
    A, B, C = A.toarray(), B.toarray(), C.toarray()
    np.testing.assert_allclose(A, [[0.9, 0.5], [0.5, 0.9]])  # 1 - 1/2 off the diagonal
    np.testing.assert_allclose(B, [[0.5], [0.55]])  # 1 - 10/20, 1 - 9/20
    np.testing.assert_allclose(C[0, 0], 1 - 4 / 5)
    np.testing.assert_allclose(C[0, 1], 1 - np.hypot(1, 4) / 5)


def test_same_seed_same_scenario_and_different_seed_differs():
    a, b = build_scenario(seed=5), build_scenario(seed=5)
    np.testing.assert_array_equal(a.B.toarray(), b.B.toarray())
    assert not np.array_equal(a.poi_xy, build_scenario(seed=6).poi_xy)


@pytest.mark.parametrize("seed", range(4))
def test_covered_mode_covers_every_poi(seed):
    scenario = build_scenario(preset("paper", deployment="covered"), seed)
    report = scenario.coverage()
    assert len(report.pois_without_sensor) == 0
    assert len(report.pois_without_actuator) == 0
    assert report.observable


def test_uniform_mode_leaves_pois_uncovered_as_planning_measured():
    missing = [len(build_scenario(seed=s).coverage().pois_without_sensor) for s in range(5)]
    assert 15 <= np.mean(missing) <= 25  # about 20 of 30 POIs unseen with Table I radii


def test_close_pois_make_table_one_a_unstable_and_it_is_reported():
    scenario = build_scenario(seed=3)  # POIs 9 and 26 are 0.35 m apart
    report = scenario.coverage()
    assert report.spectral_radius > 1.5 and not report.open_loop_stable
    assert build_scenario(seed=0).coverage().open_loop_stable


def test_scaled_preset_keeps_density():
    small, large = preset("scaled-30"), preset("scaled-300")
    assert large.n_a == 300 and large.n_s == 1000
    assert large.n_a / large.roi**2 == pytest.approx(small.n_a / small.roi**2)


def test_bad_configuration_names_the_option():
    with pytest.raises(ConfigError, match="energy_mode"):
        ScenarioConfig(energy_mode="solar")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="preset"):
        preset("huge")


def test_decomposition_is_independent_and_complete():
    scenario = build_scenario(preset("random-events"), 3)
    subs = scenario.subsystems
    states = np.concatenate([s.states for s in subs])
    assert sorted(states) == list(range(scenario.n_p))
    owner = scenario.subsystem_of_state()
    for sub in subs:
        others = np.setdiff1d(np.arange(scenario.n_p), sub.states)
        # No coupling through A, no shared actuators, across subsystems.
        A, B = scenario.A.toarray(), scenario.B.toarray()
        assert np.all(A[np.ix_(sub.states, others)] == 0)
        assert np.all(B[np.ix_(others, sub.actuators)] == 0)
        np.testing.assert_array_equal(sub.B, B[np.ix_(sub.states, sub.actuators)])
        assert np.all(owner[sub.states] == sub.index)


def test_decompose_on_a_hand_made_chain():
    A = np.eye(4) * 0.9
    A[0, 1] = A[1, 0] = 0.2
    B = np.array([[0, 0], [0, 0], [1, 0], [0.5, 0]], dtype=float)
    subs = decompose(sparse.csr_array(A), sparse.csr_array(B))
    groups = sorted(tuple(s.states) for s in subs)
    assert groups == [(0, 1), (2, 3)]
    assert [list(s.actuators) for s in subs if 2 in s.states] == [[0]]


def test_event_tracker_follows_definition_3_1():
    tracker = EventTracker(np.array([25.0, 25.0]), 0.5)
    onset, active = tracker.update([0.0, 25.2])
    assert onset.tolist() == [True, False] and active.tolist() == [True, False]
    onset, active = tracker.update([10.0, 25.0])
    assert onset.tolist() == [False, False] and active.tolist() == [True, False]
    onset, active = tracker.update([25.1, 30.0])
    assert onset.tolist() == [False, True] and active.tolist() == [False, True]


def test_delay_rows_follow_table_one_delay_model():
    scenario = build_scenario(seed=0)
    problem = first_step_problem(scenario)
    coef = delay_coefficients(scenario, scenario.x_star - 0.0).toarray()
    d = scenario.poi_actuator_distance
    i = int(problem.delay.poi[0])
    B = scenario.B.toarray()
    j = int(np.flatnonzero(B[i])[0])
    assert coef[i, j] == pytest.approx(scenario.eta[j] * 2.0 * d[i, j] * 25.0 / 1.0)
    assert np.all(coef[B == 0] == 0)
    # T_th (table1): mean over POIs of max over actuators of k_t d e / (k_p ū²), plus T_d.
    expected = np.mean(np.max(2.0 * d * 25.0 / 2500.0, axis=1)) + 2.0
    assert problem.delay.T_th[0] == pytest.approx(expected)


def test_no_delay_rows_without_positive_error():
    scenario = build_scenario(seed=0)
    hot = build_problem(scenario, np.full(30, 40.0), np.full(30, 1000.0))
    assert hot.delay is None


def test_relax_policy_makes_rows_meetable_and_reports_them():
    problem = first_step_problem(build_scenario(seed=1))
    coef = problem.delay.coef.copy()
    coef[[1, 4]] *= 1e5
    hard = problem.replace(delay=DelayRows(coef=coef, T_th=problem.delay.T_th,
                                           T_d=problem.delay.T_d, poi=problem.delay.poi))
    relaxed, rows = relax_infeasible_rows(hard, "relax")
    assert rows == [int(problem.delay.poi[1]), int(problem.delay.poi[4])]
    assert relaxed.feasibility().feasible and relaxed.m_delay == hard.m_delay
    dropped, rows_dropped = relax_infeasible_rows(hard, "drop")
    assert rows_dropped == rows and dropped.m_delay == hard.m_delay - 2


def test_coupling_components_of_a_known_graph():
    from wsancvx.scenario.coupling import coupling_components

    # POIs 0-1 coupled through A, POI 2 alone, POI 3 shares actuator 2 with POI 2;
    # actuator 3 reaches nothing; an extra link joins actuator 3 to POI 0
    A = np.eye(4) * 0.9
    A[0, 1] = A[1, 0] = 0.5
    B = np.zeros((4, 4))
    B[0, 0] = B[1, 1] = B[2, 2] = B[3, 2] = 1.0
    pois, actuators = coupling_components(A, B)
    assert pois.tolist() == [0, 0, 1, 1]
    assert actuators[:3].tolist() == [0, 0, 1] and actuators[3] not in (0, 1)
    pois, actuators = coupling_components(A, B, (np.array([0]), np.array([3])))
    assert actuators.tolist() == [0, 0, 1, 0]


def test_lda_layout_and_scenario_decomposition_agree():
    from wsancvx.problem.construction import first_step_problem
    from wsancvx.solvers.lda.layout import _labels

    scenario = build_scenario(preset("paper"), 3)
    _, poi_labels, count = _labels(first_step_problem(scenario), np.zeros(0, dtype=np.int64))
    groups = {frozenset(np.flatnonzero(poi_labels == c).tolist()) for c in range(count)}
    # LDA's subsystems are the components that hold actuators
    decomposed = {frozenset(s.states.tolist()) for s in scenario.subsystems if len(s.actuators)}
    assert {g for g in groups if g} == decomposed
