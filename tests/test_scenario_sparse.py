"""The k-d tree scenario builder against all-pairs references: the same A, B, C, the same
covered deployments, the same delay rows and thresholds, the same subsystems."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from wsancvx.problem.construction import delay_coefficients, first_step_problem
from wsancvx.scenario import build_scenario, preset, system_matrices
from wsancvx.scenario.deployment import _cover


def dense_matrices(cfg, poi, sensors, actuators):
    """Table I's matrices from all pairwise distances (the reference)."""
    def decay(d, r):
        return np.where(d < r, 1.0 - d / r, 0.0)
    A = decay(cdist(poi, poi), cfg.r_x)
    np.fill_diagonal(A, 0.9)
    return A, decay(cdist(poi, actuators), cfg.r_a), decay(cdist(sensors, poi), cfg.r_s)


def dense_cover(rng, targets, nodes, radius, side):
    """The covered mode by a full recount of all target-node distances at every target."""
    nodes = nodes.copy()
    for target in range(len(targets)):
        distance = cdist(targets, nodes)
        if np.any(distance[target] < radius):
            continue
        covers = (distance < radius).sum(axis=0)
        sole = np.zeros(len(nodes), dtype=bool)
        for t in range(len(targets)):
            inside = np.flatnonzero(distance[t] < radius)
            if len(inside) == 1:
                sole[inside[0]] = True
        free = np.flatnonzero(~sole)
        idle = free[covers[free] == 0]
        chosen = rng.choice(idle if len(idle) else free)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        rho = 0.999 * radius * np.sqrt(rng.uniform())
        point = targets[target] + rho * np.array([np.cos(angle), np.sin(angle)])
        nodes[chosen] = np.clip(point, 0.0, side)
    return nodes


@pytest.mark.parametrize("name, seed", [("paper", 0), ("paper", 3), ("random-events", 1),
                                        ("scaled-300", 2)])
def test_neighbour_queries_give_the_all_pairs_matrices(name, seed):
    scenario = build_scenario(preset(name), seed)
    reference = dense_matrices(scenario.config, scenario.poi_xy, scenario.sensor_xy,
                               scenario.actuator_xy)
    for built, expected in zip((scenario.A, scenario.B, scenario.C), reference, strict=True):
        np.testing.assert_array_equal(built.toarray(), expected)  # bit for bit
        assert built.has_canonical_format and np.all(built.data != 0)


def test_coincident_points_and_points_on_the_radius():
    cfg = preset("paper")
    poi = np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0], [1.0, 0.0]])  # twins, r_x away
    sensors = np.array([[0.0, cfg.r_s], [0.0, 0.5]])
    actuators = np.array([[cfg.r_a, 0.0], [0.0, 0.0]])
    built = system_matrices(cfg, poi, sensors, actuators)
    for got, expected in zip(built, dense_matrices(cfg, poi, sensors, actuators), strict=True):
        np.testing.assert_array_equal(got.toarray(), expected)


@pytest.mark.parametrize("name, seed", [("paper", 0), ("paper", 5), ("scaled-300", 1)])
def test_covered_mode_matches_a_full_recount(name, seed):
    cfg = preset(name)
    rng = np.random.default_rng(seed)
    targets = rng.uniform(0.0, cfg.roi, size=(cfg.n_p, 2))
    nodes = rng.uniform(0.0, cfg.roi, size=(cfg.n_s, 2))
    state = rng.bit_generator.state
    moved = _cover(rng, targets, nodes, cfg.r_s, cfg.roi)
    rng.bit_generator.state = state
    expected = dense_cover(rng, targets, nodes, cfg.r_s, cfg.roi)
    np.testing.assert_array_equal(moved, expected)
    assert not np.array_equal(moved, nodes)  # the case moved something


@pytest.mark.parametrize("rule", ["table1", "responsible"])
def test_delay_rows_and_threshold_match_the_dense_formulas(rule):
    scenario = build_scenario(preset("scaled-300", threshold_rule=rule), 4)
    cfg = scenario.config
    problem = first_step_problem(scenario)
    error = scenario.x_star - cfg.x0
    d = scenario.poi_actuator_distance
    B = scenario.B.toarray()
    coef = (cfg.k_t / cfg.k_p) * d * scenario.eta[None, :] * np.maximum(error, 0)[:, None]
    np.testing.assert_array_equal(delay_coefficients(scenario, error).toarray(),
                                  np.where(B != 0, coef, 0.0))
    t_full = cfg.k_t * d * np.maximum(error, 0)[:, None] / (cfg.k_p * cfg.u_max**2)
    rows = problem.delay.poi
    if rule == "table1":
        expected = np.mean(np.max(t_full, axis=1))
    else:
        expected = np.mean(np.max(np.where(B[rows] != 0, t_full[rows], 0.0), axis=1))
    assert problem.delay.T_th[0] == expected + cfg.T_d


def test_subsystem_blocks_are_the_dense_sub_blocks():
    scenario = build_scenario(preset("scaled-300"), 0)
    A, B = scenario.A.toarray(), scenario.B.toarray()
    for sub in scenario.subsystems:
        np.testing.assert_array_equal(sub.A, A[np.ix_(sub.states, sub.states)])
        np.testing.assert_array_equal(sub.B, B[np.ix_(sub.states, sub.actuators)])
        expected = np.flatnonzero(np.any(B[sub.states] != 0, axis=0))
        np.testing.assert_array_equal(sub.actuators, expected)


def test_large_presets_scale_the_sensors():
    for n in (30_000, 100_000):
        cfg = preset(f"scaled-{n}")
        assert cfg.n_a == cfg.n_p == n and cfg.n_s == round(100 * n / 30)
