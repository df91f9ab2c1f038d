"""S-A topology of Section IV-A: Voronoi partition, clusters Ξ_i, fusion centres, messages.

Partition
    Every sensor reports to its nearest working actuator (the Voronoi cell of the actuator
    it lies in). Distance ties (equal within 1e-12, relative and absolute) go to the lowest
    actuator index, however many actuators tie.

Clusters
    Ξ_i is the set of actuators that receive at least one reading of a state of subsystem i.

Fusion centres (heads)
    The paper requires that no actuator heads two clusters and leaves the rule open. Here the
    weight of a (cluster, member) pair is the number of readings of the cluster's states the
    member receives itself (readings it would not have to wait for). A pair is elected when
    it is heavier than every other pair that shares its cluster or its actuator (ties:
    lower subsystem index, then lower actuator index). Each actuator can apply this rule
    with what it knows locally (its own weights and those of its co-members); repeated
    until no pair is left, it yields the greedy matching of the pairs in that order
    (Preis's locally-dominant-edge rule).

    When greedy leaves a cluster without a head although a head-per-cluster assignment
    exists, an augmenting path (Kuhn) moves some heads; those clusters are listed in
    :attr:`Topology.repaired` (this step needs a search beyond one hop). When no such
    assignment exists (e.g. two clusters whose only member is the same actuator), the
    remaining clusters take their heaviest member even though it already heads another
    cluster; those actuators are listed in :attr:`Topology.shared_heads`. A cluster with no
    member (no working actuator receives a reading of its states) has head -1 and is listed
    in :attr:`Topology.headless`; its estimate is the prediction.

Re-election
    :func:`reelect` keeps every surviving head that is still a member of its cluster and
    elects heads, by the same rule, only for clusters that lost theirs.

Messages (one control step, single-hop links between actuators)
    sensor reports (one packet per sensor with at least one reading), relays (one packet per
    non-head member of each cluster, carrying its readings of that cluster's states), and
    estimate messages (the head sends x_i(k|k) to every other working responsible actuator
    of 𝒜_i for the A-A coordination).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.spatial import cKDTree

from wsancvx.errors import ConfigError
from wsancvx.scenario.deployment import Scenario
from wsancvx.typing import IntArray

#: Distances equal within this (relative and absolute, in metres) count as a tie.
TIE_TOLERANCE = 1e-12


@dataclass(frozen=True)
class MessageCounts:
    """Packets sent in one step of Algorithm 1.

    Attributes
    ----------
    sensor_reports
        Sensor → actuator packets (sensors with at least one reading and a working actuator).
    relay_messages
        Member → head packets (one per non-head member of each cluster).
    relayed_scalars
        Scalar readings carried by those relay packets.
    estimate_messages
        Head → responsible-actuator packets carrying x_i(k|k).
    """

    sensor_reports: int
    relay_messages: int
    relayed_scalars: int
    estimate_messages: int

    @property
    def total_packets(self) -> int:
        """All packets of the step."""
        return self.sensor_reports + self.relay_messages + self.estimate_messages


@dataclass(frozen=True)
class Topology:
    """Partition, clusters and heads of one deployment (see the module docstring).

    Attributes
    ----------
    owner
        Actuator each sensor reports to, shape (n_s,); -1 when every actuator failed.
    weights
        Readings of subsystem i's states received by actuator a, shape (κ, n_a), as a CSR
        matrix of the positive counts (a cluster is one row's columns).
    clusters
        Ξ_i per subsystem (sorted actuator indices).
    heads
        Fusion centre of each subsystem, shape (κ,); -1 for an empty cluster.
    failed
        Failed actuators (they neither receive readings nor head clusters).
    repaired
        Subsystems whose head was set by the augmenting-path repair.
    shared_heads
        Actuators that head more than one cluster because no other assignment exists.
    headless
        Subsystems with an empty cluster.
    messages
        Packet counts of one step.
    """

    owner: IntArray
    weights: sparse.csr_array
    clusters: tuple[IntArray, ...]
    heads: IntArray
    failed: frozenset[int]
    repaired: tuple[int, ...]
    shared_heads: tuple[int, ...]
    headless: tuple[int, ...]
    messages: MessageCounts = field(repr=False)

    @property
    def satisfies_rule(self) -> bool:
        """Whether no actuator heads two clusters."""
        return not self.shared_heads

    def head_of(self, subsystem: int) -> int:
        """Fusion centre of a subsystem (-1 if none)."""
        return int(self.heads[subsystem])

    def partition(self, actuator: int) -> IntArray:
        """Sensors in the Voronoi cell of ``actuator``."""
        return np.flatnonzero(self.owner == actuator).astype(np.int64)


def voronoi_owner(
    sensor_xy: NDArray[np.float64],
    actuator_xy: NDArray[np.float64],
    failed: Iterable[int] = (),
) -> IntArray:
    """Nearest working actuator of each sensor (ties to the lower index; -1 if none works).

    The k-d tree gives the nearest distance d; every working actuator within d (plus
    :data:`TIE_TOLERANCE`) is then collected, so ties among any number of equidistant
    actuators (integer grids have up to 12 at one distance) go to the lowest index.
    """
    failed_set = set(int(a) for a in failed)
    alive = np.array([a for a in range(len(actuator_xy)) if a not in failed_set], dtype=np.int64)
    if len(sensor_xy) == 0:
        return np.zeros(0, dtype=np.int64)
    if alive.size == 0:
        return np.full(len(sensor_xy), -1, dtype=np.int64)
    tree = cKDTree(actuator_xy[alive])
    nearest, _ = tree.query(sensor_xy, k=1)
    radius = np.asarray(nearest, dtype=float) * (1.0 + TIE_TOLERANCE) + TIE_TOLERANCE
    hits = tree.query_ball_point(sensor_xy, radius)
    return np.array([alive[min(h)] for h in hits], dtype=np.int64)


def cluster_weights(scenario: Scenario, owner: IntArray) -> sparse.csr_array:
    """Readings of each subsystem's states that each actuator receives, shape (κ, n_a), as
    a CSR matrix of the positive counts."""
    sensors, pois = scenario.measurement_pairs()
    sub_of = scenario.subsystem_of_state()
    received = owner[sensors] >= 0
    rows, cols = sub_of[pois[received]], owner[sensors[received]]
    weights = sparse.csr_array((np.ones(len(rows), dtype=np.int64), (rows, cols)),
                               shape=(len(scenario.subsystems), scenario.n_a))
    weights.sum_duplicates()
    return weights


class _Pairs:
    """The (cluster, member) pairs of a weight matrix: members per cluster, weight per pair."""

    def __init__(self, weights: IntArray | sparse.sparray) -> None:
        matrix = sparse.csr_array(weights)
        matrix.sum_duplicates()
        coo = matrix.tocoo()
        positive = coo.data > 0
        self.rows = coo.row[positive].astype(np.int64)
        self.cols = coo.col[positive].astype(np.int64)
        self.values = coo.data[positive].astype(np.int64)
        self.kappa = int(matrix.shape[0])
        bounds = np.searchsorted(self.rows, np.arange(self.kappa + 1))
        self.members = [self.cols[bounds[i]:bounds[i + 1]] for i in range(self.kappa)]
        self.weight = dict(zip(zip(self.rows.tolist(), self.cols.tolist(), strict=True),
                               self.values.tolist(), strict=True))

    def key(self, i: int, a: int) -> tuple[int, int, int]:
        """The total order of the pairs: heavier first, then lower subsystem, then actuator."""
        return (-self.weight.get((i, a), 0), i, a)


def elect_heads(
    weights: IntArray | sparse.sparray, incumbents: dict[int, int] | None = None
) -> tuple[IntArray, tuple[int, ...], tuple[int, ...]]:
    """Elect one head per non-empty cluster so that no actuator heads two clusters.

    Parameters
    ----------
    weights
        (κ, n_a) readings per (subsystem, actuator), dense or sparse; cluster i is
        ``weights[i] > 0``.
    incumbents
        Heads kept as they are (subsystem → actuator), e.g. after a failure elsewhere.

    Returns
    -------
    heads, repaired, shared_heads
        Head per subsystem (-1 for empty clusters), subsystems whose head came from the
        augmenting-path repair, and actuators heading several clusters (fallback).
    """
    pairs = _Pairs(weights)
    kappa, members = pairs.kappa, pairs.members
    heads = np.full(kappa, -1, dtype=np.int64)
    heading: dict[int, int] = {}  # actuator -> subsystem it heads
    for i, a in (incumbents or {}).items():
        if pairs.weight.get((i, a), 0) > 0 and a not in heading:
            heads[i], heading[a] = a, i
    # Greedy in the total order of the pairs = the locally-dominant-pair rule.
    order = np.lexsort((pairs.cols, pairs.rows, -pairs.values))
    for i, a in zip(pairs.rows[order].tolist(), pairs.cols[order].tolist(), strict=True):
        if heads[i] < 0 and a not in heading:
            heads[i], heading[a] = a, i
    repaired: list[int] = []
    for i in range(kappa):
        if heads[i] < 0 and members[i].size and _augment(i, pairs, heads, heading, set()):
            repaired.append(i)
    shared: set[int] = set()
    for i in range(kappa):
        if heads[i] < 0 and members[i].size:
            best = min(members[i].tolist(), key=lambda a: pairs.key(i, a))
            heads[i] = int(best)
            shared.add(int(best))
    return heads, tuple(repaired), tuple(sorted(shared))


def _augment(
    i: int,
    pairs: _Pairs,
    heads: IntArray,
    heading: dict[int, int],
    visited: set[int],
) -> bool:
    """Kuhn's augmenting path from headless cluster ``i``; True when it found a head."""
    for a in sorted(pairs.members[i].tolist(), key=lambda a: pairs.key(i, a)):
        if a in visited:
            continue
        visited.add(a)
        other = heading.get(a)
        if other is None or _augment(other, pairs, heads, heading, visited):
            heads[i], heading[a] = a, i
            return True
    return False


def message_counts(
    scenario: Scenario, owner: IntArray, weights: IntArray | sparse.sparray, heads: IntArray,
    failed: frozenset[int],
) -> MessageCounts:
    """Packets of one step for this partition and these heads."""
    sensors, _ = scenario.measurement_pairs()
    reporting = np.unique(sensors)
    reports = int(np.count_nonzero(owner[reporting] >= 0)) if reporting.size else 0
    pairs = _Pairs(weights)
    relaying = pairs.cols != heads[pairs.rows]  # every member but the head relays
    relays = int(np.count_nonzero(relaying))
    scalars = int(pairs.values[relaying].sum())
    estimates = 0
    for i, sub in enumerate(scenario.subsystems):
        head = int(heads[i])
        responsible = [int(a) for a in sub.actuators if int(a) not in failed]
        estimates += sum(1 for a in responsible if a != head)
    return MessageCounts(reports, relays, scalars, estimates)


def _check_failed(scenario: Scenario, failed_actuators: Iterable[int]) -> frozenset[int]:
    failed = frozenset(int(a) for a in failed_actuators)
    bad = [a for a in failed if not 0 <= a < scenario.n_a]
    if bad:
        raise ConfigError("failed_actuators", f"indices {bad} are outside [0, {scenario.n_a})")
    return failed


def _assemble(
    scenario: Scenario, failed: frozenset[int], incumbents: dict[int, int] | None
) -> Topology:
    owner = voronoi_owner(scenario.sensor_xy, scenario.actuator_xy, failed)
    weights = cluster_weights(scenario, owner)
    heads, repaired, shared = elect_heads(weights, incumbents)
    clusters = tuple(members.astype(np.int64) for members in _Pairs(weights).members)
    headless = tuple(i for i, c in enumerate(clusters) if c.size == 0)
    return Topology(
        owner=owner,
        weights=weights,
        clusters=clusters,
        heads=heads,
        failed=failed,
        repaired=repaired,
        shared_heads=shared,
        headless=headless,
        messages=message_counts(scenario, owner, weights, heads, failed),
    )


def build_topology(scenario: Scenario, failed_actuators: Iterable[int] = ()) -> Topology:
    """Partition the sensors, form the clusters and elect their heads from scratch.

    Parameters
    ----------
    scenario
        The deployment.
    failed_actuators
        Actuators out of function: their sensors report to the next-nearest working one.
    """
    return _assemble(scenario, _check_failed(scenario, failed_actuators), None)


def reelect(scenario: Scenario, topology: Topology, failed_actuators: Iterable[int]) -> Topology:
    """Re-partition after (more) actuators fail, keeping every head that survives.

    Parameters
    ----------
    scenario
        The deployment ``topology`` was built for.
    topology
        The current topology.
    failed_actuators
        Actuators that have failed now (added to those already failed).
    """
    failed = _check_failed(scenario, failed_actuators) | topology.failed
    incumbents = {
        i: int(a) for i, a in enumerate(topology.heads)
        if a >= 0 and int(a) not in failed and int(a) not in topology.shared_heads
    }
    return _assemble(scenario, failed, incumbents)
