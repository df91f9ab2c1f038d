"""Voronoi partition, clusters, head election and re-election on hand-made layouts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from wsancvx.errors import ConfigError
from wsancvx.scenario import (
    Scenario,
    ScenarioConfig,
    build_scenario,
    decompose,
    preset,
    system_matrices,
)
from wsancvx.scenario.topology import build_topology, elect_heads, reelect, voronoi_owner


def layout(poi, sensors, actuators, **config) -> Scenario:
    """A scenario with hand-placed nodes."""
    cfg = ScenarioConfig(n_p=len(poi), n_s=len(sensors), n_a=len(actuators), **config)
    poi_xy, s_xy, a_xy = (np.asarray(v, dtype=float) for v in (poi, sensors, actuators))
    A, B, C = system_matrices(cfg, poi_xy, s_xy, a_xy)
    return Scenario(config=cfg, seed=0, poi_xy=poi_xy, sensor_xy=s_xy, actuator_xy=a_xy,
                    eta=np.zeros(len(actuators)), A=A, B=B, C=C, subsystems=decompose(A, B))


def fig3_layout() -> Scenario:
    """Fig. 3 in miniature: P0, P1 coupled, seen by sensors of A0 and A1; P2 apart."""
    return layout(
        poi=[(10, 10), (11, 10), (100, 100)],
        sensors=[(9, 12), (12, 12), (10.5, 8), (100, 98), (140, 140)],
        actuators=[(5, 10), (17, 10), (100, 105)],
    )


def conflict_layout() -> Scenario:
    """A0 is the heaviest member of cluster 0 and tied-heaviest of cluster 1."""
    return layout(
        poi=[(10, 10), (20, 10)],
        sensors=[(12, 10), (11, 10.5), (10, 14), (18, 10), (20, 14)],
        actuators=[(15, 10), (10, 16), (20, 16)],
        r_a=3.0,
    )


def test_fig3_partition_clusters_heads_and_messages() -> None:
    sc = fig3_layout()
    assert [list(s.states) for s in sc.subsystems] == [[0, 1], [2]]
    topo = build_topology(sc)
    assert list(topo.owner) == [0, 1, 0, 2, 2]
    assert [list(c) for c in topo.clusters] == [[0, 1], [2]]
    assert topo.weights.toarray()[0].tolist() == [4, 2, 0]
    assert list(topo.heads) == [0, 2]
    assert topo.satisfies_rule and not topo.repaired and not topo.headless
    m = topo.messages
    # S4 sees nothing; A1 relays its 2 readings of x_0 to A0; A0 sends x_0 to A1.
    assert (m.sensor_reports, m.relay_messages, m.relayed_scalars, m.estimate_messages) == (
        4, 1, 2, 1)
    assert m.total_packets == 6
    assert list(topo.partition(0)) == [0, 2]


def test_no_actuator_heads_two_clusters() -> None:
    topo = build_topology(conflict_layout())
    assert topo.weights.toarray().tolist() == [[2, 1, 0], [1, 0, 1]]
    assert list(topo.heads) == [0, 2]
    assert topo.satisfies_rule


def test_head_reelection_when_the_head_fails() -> None:
    sc = fig3_layout()
    topo = build_topology(sc)
    after = reelect(sc, topo, failed_actuators=[0])
    assert list(after.owner) == [1, 1, 1, 2, 2]
    assert list(after.heads) == [1, 2]
    assert after.failed == frozenset({0})
    assert after.messages.relay_messages == 0
    # A member other than the head fails: heads are kept.
    assert list(reelect(sc, topo, failed_actuators=[1]).heads) == [0, 2]


def test_reelection_repairs_when_the_only_member_is_a_head() -> None:
    sc = conflict_layout()
    after = reelect(sc, build_topology(sc), failed_actuators=[2])
    # S4 now reports to A0, the only member of cluster 1; A0 hands cluster 0 over to A1.
    assert after.weights.toarray().tolist() == [[2, 1, 0], [2, 0, 0]]
    assert list(after.heads) == [1, 0]
    assert after.repaired == (1,)
    assert after.satisfies_rule


def test_elect_heads_repair_fallback_and_incumbents() -> None:
    heads, repaired, shared = elect_heads(np.array([[3, 1], [2, 0]]))
    assert list(heads) == [1, 0] and repaired == (1,) and shared == ()
    heads, repaired, shared = elect_heads(np.array([[1, 0], [2, 0]]))
    assert list(heads) == [0, 0] and shared == (0,)
    heads, _, _ = elect_heads(np.array([[0, 0], [0, 5]]))
    assert list(heads) == [-1, 1]
    heads, _, _ = elect_heads(np.array([[3, 1]]), incumbents={0: 1})
    assert list(heads) == [1]


def test_voronoi_ties_and_brute_force() -> None:
    owner = voronoi_owner(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0], [-1.0, 0.0]]))
    assert list(owner) == [0]
    owner = voronoi_owner(np.array([[0.0, 0.0]]), np.array([[-1.0, 0.0], [1.0, 0.0]]))
    assert list(owner) == [0]
    sc = build_scenario(preset("paper"), seed=7)
    failed = [3, 5, 11]
    d = cdist(sc.sensor_xy, sc.actuator_xy)
    d[:, failed] = np.inf
    assert np.array_equal(voronoi_owner(sc.sensor_xy, sc.actuator_xy, failed),
                          np.argmin(d, axis=1))


def test_every_actuator_failed() -> None:
    sc = fig3_layout()
    topo = build_topology(sc, failed_actuators=range(3))
    assert np.all(topo.owner == -1)
    assert topo.headless == (0, 1) and list(topo.heads) == [-1, -1]
    assert topo.messages.total_packets == 0


def test_bad_failed_index() -> None:
    with pytest.raises(ConfigError, match="failed_actuators"):
        build_topology(fig3_layout(), failed_actuators=[3])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_paper_seeds_consistent(seed: int) -> None:
    sc = build_scenario(preset("paper", deployment="covered"), seed)
    topo = build_topology(sc)
    for i, members in enumerate(topo.clusters):
        assert members.size > 0  # covered: every POI has a sensor
        assert topo.heads[i] in members
    heads = list(topo.heads)
    repeated = {a for a in heads if heads.count(a) > 1}
    assert repeated == set(topo.shared_heads)
    assert topo.messages.relay_messages == sum(len(c) - 1 for c in topo.clusters)
    assert topo.weights.sum() == len(sc.measurement_pairs()[0])


def test_voronoi_ties_on_integer_grids_go_to_the_lowest_index() -> None:
    """3 or more equidistant actuators (integer grids): the lowest index wins, as documented
    (the former k = 2 query got 228 of 668 such sensors wrong on these layouts)."""
    rng = np.random.default_rng(0)
    many_ties = 0
    for _ in range(300):
        side = int(rng.integers(3, 30))
        actuators = np.unique(rng.integers(0, side, size=(int(rng.integers(3, 60)), 2)), axis=0)
        actuators = rng.permutation(actuators).astype(float)
        sensors = rng.integers(0, side, size=(50, 2)) + rng.choice([0.0, 0.5], size=(50, 2))
        failed = rng.choice(len(actuators), size=len(actuators) // 4, replace=False)
        d = cdist(sensors, actuators)
        d[:, failed] = np.inf
        nearest = d.min(axis=1, keepdims=True)
        tied = np.abs(d - nearest) <= 1e-9
        many_ties += int(np.sum(tied.sum(axis=1) >= 3))
        expected = np.argmax(tied, axis=1)  # first (lowest) tied index
        assert np.array_equal(voronoi_owner(sensors, actuators, failed), expected)
    assert many_ties > 300
    # Twelve actuators at distance 5 from the origin, listed in a scrambled order.
    ring = np.array([(5, 0), (-5, 0), (0, 5), (0, -5), (3, 4), (4, 3), (-3, 4), (-4, 3),
                     (3, -4), (4, -3), (-3, -4), (-4, -3)], dtype=float)
    order = np.random.default_rng(1).permutation(12)
    assert list(voronoi_owner(np.zeros((1, 2)), ring[order])) == [0]
    assert list(voronoi_owner(np.zeros((1, 2)), ring[order], failed=[0, 1])) == [2]
