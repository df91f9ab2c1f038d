"""Scenario: Table I's configuration, presets, and a seeded deployment building A, B, C.

The matrices follow Table I of the paper literally:

* ``a_ij = 1 - d_ij / r_x`` for POIs closer than ``r_x`` (i != j), ``a_ii = 0.9``;
* ``b_ij = 1 - d_ij / r_a`` for POI i and actuator j closer than ``r_a``;
* ``c_ij = 1 - d_ij / r_s`` for sensor i and POI j closer than ``r_s``.

Two deployment modes exist because the paper assumes an observable and controllable
system while a literally uniform deployment with Table I's radii leaves many POIs unseen:

``uniform``
    every node uniformly at random in the ROI.
``covered``
    uniform first; then, for each POI without a sensor within ``r_s`` (an actuator within
    ``r_a``), one sensor (actuator) that is not the only cover of another POI is moved to a
    uniformly random point of the disc of that radius around the POI.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from wsancvx.errors import ConfigError
from wsancvx.scenario.config import ScenarioConfig
from wsancvx.scenario.coupling import coupling_components
from wsancvx.typing import FloatArray, IntArray


@dataclass(frozen=True)
class Subsystem:
    """One of the κ independent subsystems of Section IV-A.

    Attributes
    ----------
    index
        Position of the subsystem in :attr:`Scenario.subsystems`.
    states
        Global indices of its POIs (states x_i).
    actuators
        Global indices of its responsible actuators 𝒜_i (empty if no actuator reaches it).
    A, B
        The sub-blocks A_i (states × states) and B_i (states × actuators).
    """

    index: int
    states: IntArray
    actuators: IntArray
    A: FloatArray
    B: FloatArray


@dataclass(frozen=True)
class CoverageReport:
    """Coverage and rank tests of a deployment (the paper assumes both ranks are full)."""

    pois_without_sensor: IntArray
    pois_without_actuator: IntArray
    controllability_rank_deficiency: int
    observability_rank_deficiency: int
    spectral_radius: float = 0.0

    @property
    def controllable(self) -> bool:
        """Whether the PBH test finds (A, B) controllable."""
        return self.controllability_rank_deficiency == 0

    @property
    def open_loop_stable(self) -> bool:
        """Whether A is Schur stable (Table I's A is not when two POIs are very close:
        a_ij = 1 - d_ij / r_x next to a_ii = 0.9 gives an eigenvalue near 1.9)."""
        return self.spectral_radius < 1.0

    @property
    def observable(self) -> bool:
        """Whether the PBH test finds (A, C) observable."""
        return self.observability_rank_deficiency == 0

    def as_dict(self) -> dict[str, object]:
        """Plain-Python summary (for JSON and tables)."""
        return {
            "pois_without_sensor": len(self.pois_without_sensor),
            "pois_without_actuator": len(self.pois_without_actuator),
            "controllable": self.controllable,
            "observable": self.observable,
            "controllability_rank_deficiency": self.controllability_rank_deficiency,
            "observability_rank_deficiency": self.observability_rank_deficiency,
            "spectral_radius": self.spectral_radius,
            "open_loop_stable": self.open_loop_stable,
        }


@dataclass(frozen=True)
class Scenario:
    """A seeded deployment with its system matrices.

    Build one with :func:`build_scenario`. Positions are in metres; ``C`` has one row per
    sensor (sensor i measures every POI j with ``C[i, j] != 0``). A, B and C are CSR
    matrices (scipy.sparse, canonical form: only the couplings within the radii are stored).
    """

    config: ScenarioConfig
    seed: int
    poi_xy: FloatArray
    sensor_xy: FloatArray
    actuator_xy: FloatArray
    eta: FloatArray
    A: sparse.csr_array
    B: sparse.csr_array
    C: sparse.csr_array
    subsystems: tuple[Subsystem, ...] = field(repr=False)

    @property
    def n_p(self) -> int:
        """Number of POIs (states)."""
        return self.config.n_p

    @property
    def n_a(self) -> int:
        """Number of actuators."""
        return self.config.n_a

    @property
    def n_s(self) -> int:
        """Number of sensors."""
        return self.config.n_s

    @property
    def poi_actuator_distance(self) -> FloatArray:
        """d_ij between POI i and actuator j (n_p × n_a, dense: small networks only; the
        problem construction uses :meth:`responsible_distances`)."""
        return cdist(self.poi_xy, self.actuator_xy)

    def responsible_distances(self) -> tuple[IntArray, IntArray, FloatArray]:
        """(POI, actuator, d_ij) on the support of B, in B's CSR order."""
        B = self.B
        pois = np.repeat(np.arange(self.n_p, dtype=np.int64), np.diff(B.indptr))
        actuators = B.indices.astype(np.int64)
        return pois, actuators, _distances(self.poi_xy[pois], self.actuator_xy[actuators])

    def farthest_actuator_distance(self) -> FloatArray:
        """max_j d_ij for each POI i over all actuators.

        The farthest point of a finite set from any point is a vertex of the set's convex
        hull, so only the hull's vertices are measured (the same distances as a full
        :meth:`poi_actuator_distance`, hence the same maxima).
        """
        candidates = _hull_vertices(self.actuator_xy)
        far = np.zeros(self.n_p)
        for start in range(0, self.n_p, 4096):  # chunks keep the block small
            block = cdist(self.poi_xy[start:start + 4096], self.actuator_xy[candidates])
            far[start:start + 4096] = block.max(axis=1, initial=0.0)
        return far

    @property
    def x_star(self) -> FloatArray:
        """The requirement vector x*."""
        return np.full(self.n_p, self.config.x_star)

    @property
    def Q(self) -> FloatArray:
        """Process-noise covariance."""
        return self.config.q_var * np.eye(self.n_p)

    def coverage(self) -> CoverageReport:
        """Coverage of POIs by sensors and actuators, and PBH rank tests."""
        A = self.A.toarray()
        return CoverageReport(
            pois_without_sensor=np.flatnonzero(np.bincount(self.C.indices,
                                                           minlength=self.n_p) == 0),
            pois_without_actuator=np.flatnonzero(np.diff(self.B.indptr) == 0),
            # the PBH tests and the spectrum are dense (O(n_p³)): small networks only
            controllability_rank_deficiency=_pbh_deficiency(A, self.B.toarray()),
            observability_rank_deficiency=_pbh_deficiency(A.T, self.measurement_matrix().T),
            spectral_radius=float(np.max(np.abs(np.linalg.eigvals(A)))),
        )

    def measurement_pairs(self) -> tuple[IntArray, IntArray]:
        """(sensor, POI) index pairs of the scalar measurements z_p^j of equation (2)."""
        C = self.C  # canonical CSR: row-major order, as np.nonzero of the dense C
        sensors = np.repeat(np.arange(C.shape[0], dtype=np.int64), np.diff(C.indptr))
        return sensors, C.indices.astype(np.int64)

    def measurement_matrix(self) -> FloatArray:
        """One row per scalar measurement: row r measures POI p_r with coefficient c_p^j.

        Equation (2) gives each sensor one noisy reading per POI in range, so the
        observation model stacks these scalars rather than the rows of C.
        """
        _, pois = self.measurement_pairs()
        H = np.zeros((len(pois), self.n_p))
        H[np.arange(len(pois)), pois] = self.C.data
        return H

    def subsystem_of_state(self) -> IntArray:
        """Index of the subsystem holding each state."""
        out = np.empty(self.n_p, dtype=np.int64)
        for sub in self.subsystems:
            out[sub.states] = sub.index
        return out


def _pbh_deficiency(A: FloatArray, B: FloatArray) -> int:
    """Largest rank deficiency of [A - λI, B] over the eigenvalues λ of A (PBH test)."""
    n = A.shape[0]
    eigenvalues = np.linalg.eigvals(A)
    distinct: list[complex] = []
    for lam in eigenvalues:
        if all(abs(lam - other) > 1e-8 for other in distinct):
            distinct.append(complex(lam))
    worst = 0
    for lam in distinct:
        pencil = np.hstack([A - lam * np.eye(n), B.astype(complex)])
        worst = max(worst, n - int(np.linalg.matrix_rank(pencil, tol=1e-9)))
    return worst


def _distances(a: FloatArray, b: FloatArray) -> FloatArray:
    """Euclidean distances of paired rows, computed as :func:`cdist` does (same floats)."""
    dx = a[:, 0] - b[:, 0]
    dy = a[:, 1] - b[:, 1]
    return np.sqrt(dx * dx + dy * dy)


def _hull_vertices(points: FloatArray) -> IntArray:
    """Indices of the convex hull's vertices (all points when the hull is degenerate)."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 4:
        return np.arange(len(points), dtype=np.int64)
    try:
        return np.asarray(ConvexHull(points).vertices, dtype=np.int64)
    except QhullError:  # collinear or coincident points
        return np.arange(len(points), dtype=np.int64)


#: Pairs are collected within the radius times this, then filtered exactly (d < r), so a
#: k-d tree's own rounding of the distance never drops a pair.
_QUERY_SLACK = 1.0 + 1e-9


def _pairs_within(tree_a: cKDTree, tree_b: cKDTree, radius: float
                  ) -> tuple[IntArray, IntArray, FloatArray]:
    """(i, j, d_ij) for every point i of ``tree_a`` and j of ``tree_b`` with d_ij < radius,
    sorted by (i, j)."""
    pairs = tree_a.sparse_distance_matrix(tree_b, radius * _QUERY_SLACK, output_type="ndarray")
    i = pairs["i"].astype(np.int64)
    j = pairs["j"].astype(np.int64)
    d = _distances(tree_a.data[i], tree_b.data[j])
    keep = d < radius
    i, j, d = i[keep], j[keep], d[keep]
    order = np.lexsort((j, i))
    return i[order], j[order], d[order]


def _decay_matrix(rows: IntArray, cols: IntArray, distance: FloatArray, radius: float,
                  shape: tuple[int, int]) -> sparse.csr_array:
    """Table I's coupling law 1 - d / r on the pairs within the radius, as a CSR matrix."""
    values = 1.0 - distance / radius
    matrix = sparse.csr_array((values, (rows, cols)), shape=shape)
    matrix.sum_duplicates()
    matrix.eliminate_zeros()
    return matrix


def system_matrices(
    config: ScenarioConfig, poi_xy: FloatArray, sensor_xy: FloatArray, actuator_xy: FloatArray
) -> tuple[sparse.csr_array, sparse.csr_array, sparse.csr_array]:
    """Build A, B, C from node positions exactly as Table I writes them.

    Neighbour queries on k-d trees (:mod:`scipy.spatial`) find the pairs within each
    radius, so the work grows with the number of couplings, not with the number of pairs.
    """
    n_p = len(poi_xy)
    pois, sensors, actuators = cKDTree(poi_xy), cKDTree(sensor_xy), cKDTree(actuator_xy)
    i, j, d = _pairs_within(pois, pois, config.r_x)
    off = i != j
    diagonal = np.arange(n_p, dtype=np.int64)
    A = _decay_matrix(np.concatenate([i[off], diagonal]), np.concatenate([j[off], diagonal]),
                      np.concatenate([d[off], np.full(n_p, 0.1 * config.r_x)]), config.r_x,
                      (n_p, n_p))
    A.data[A.indices == np.repeat(diagonal, np.diff(A.indptr))] = 0.9  # a_ii = 0.9 exactly
    B = _decay_matrix(*_pairs_within(pois, actuators, config.r_a), config.r_a,
                      (n_p, len(actuator_xy)))
    C = _decay_matrix(*_pairs_within(sensors, pois, config.r_s), config.r_s,
                      (len(sensor_xy), n_p))
    return A, B, C


class _Coverage:
    """Which targets each node covers (d < radius), kept up to date as nodes move.

    Per target: the number of nodes covering it and the sum of their indices (so the one
    cover of a singly covered target is known); per node: the number of targets it covers
    and of targets it alone covers. Moving a node touches only the targets near its old and
    new positions (k-d tree queries), never all pairs.
    """

    def __init__(self, targets: FloatArray, nodes: FloatArray, radius: float) -> None:
        self.targets, self.nodes, self.radius = targets, nodes, radius
        self.tree = cKDTree(targets)
        self.count = np.zeros(len(targets), dtype=np.int64)
        self.index_sum = np.zeros(len(targets), dtype=np.int64)
        self.covers = np.zeros(len(nodes), dtype=np.int64)
        self.sole = np.zeros(len(nodes), dtype=np.int64)
        node_tree = cKDTree(nodes)
        t, n, _ = _pairs_within(self.tree, node_tree, radius)
        np.add.at(self.count, t, 1)
        np.add.at(self.index_sum, t, n)
        self.covers[:] = np.bincount(n, minlength=len(nodes))
        single = self.count == 1
        np.add.at(self.sole, self.index_sum[single], 1)

    def _near(self, node: int) -> IntArray:
        """Targets within the radius of a node's current position."""
        point = self.nodes[node]
        found = np.asarray(self.tree.query_ball_point(point, self.radius * _QUERY_SLACK),
                           dtype=np.int64)
        inside = _distances(self.targets[found], np.broadcast_to(point, (len(found), 2)))
        return found[inside < self.radius]

    def _update(self, node: int, targets: IntArray, sign: int) -> None:
        for t in targets.tolist():  # the few targets around one node
            before = int(self.count[t])
            if before == 1:
                self.sole[self.index_sum[t]] -= 1
            self.count[t] += sign
            self.index_sum[t] += sign * node
            if self.count[t] == 1:
                self.sole[self.index_sum[t]] += 1
        self.covers[node] += sign * len(targets)

    def move(self, node: int, point: FloatArray) -> None:
        """Move a node and update the counts around its old and new positions."""
        self._update(node, self._near(node), -1)
        self.nodes[node] = point
        self._update(node, self._near(node), +1)


def _cover(
    rng: np.random.Generator, targets: FloatArray, nodes: FloatArray, radius: float, side: float
) -> FloatArray:
    """Move nodes so that every target has one within ``radius`` (the ``covered`` mode).

    Targets are visited in order; for one without a node within the radius, a node that
    is not the only cover of another target (preferably one that covers nothing) is moved
    to a uniformly random point of the disc around it. The counts are kept by
    :class:`_Coverage`, so the draws are those of a full recount at every target.
    """
    nodes = nodes.copy()
    coverage = _Coverage(targets, nodes, radius)
    for target in range(len(targets)):
        if coverage.count[target] > 0:
            continue
        free = np.flatnonzero(coverage.sole == 0)
        if len(free) == 0:
            raise ConfigError("deployment", "too few nodes to cover every POI")
        # Prefer nodes that cover nothing, so coverage elsewhere is kept.
        idle = free[coverage.covers[free] == 0]
        chosen = int(rng.choice(idle if len(idle) else free))
        angle = rng.uniform(0.0, 2.0 * np.pi)
        rho = 0.999 * radius * np.sqrt(rng.uniform())
        point = targets[target] + rho * np.array([np.cos(angle), np.sin(angle)])
        coverage.move(chosen, np.clip(point, 0.0, side))
    return nodes


def _blocks(matrix: sparse.csr_array, row_label: IntArray, col_label: IntArray, count: int
            ) -> list[FloatArray]:
    """The dense diagonal blocks of a matrix whose rows and columns are labelled by component
    (entries join a row and a column of one component; label -1: in no block), all scattered
    into one buffer at once rather than sliced block by block."""
    rows_of = np.bincount(row_label[row_label >= 0], minlength=count)
    cols_of = np.bincount(col_label[col_label >= 0], minlength=count)
    # position of each row (column) among its component's, in ascending order
    row_pos = _rank_within(row_label, count)
    col_pos = _rank_within(col_label, count)
    size = rows_of * cols_of
    offset = np.concatenate([[0], np.cumsum(size)])
    buffer = np.zeros(int(offset[-1]))
    coo = sparse.coo_array(matrix)
    component = row_label[coo.row]
    assert np.all(component == col_label[coo.col]), "an entry joins two components"
    flat = offset[component] + row_pos[coo.row] * cols_of[component] + col_pos[coo.col]
    buffer[flat] = coo.data
    return [buffer[offset[c]:offset[c + 1]].reshape(rows_of[c], cols_of[c])
            for c in range(count)]


def _rank_within(label: IntArray, count: int) -> IntArray:
    """The rank of each index among the indices with its label (ascending; -1 unlabelled)."""
    rank = np.full(len(label), -1, dtype=np.int64)
    labelled = np.flatnonzero(label >= 0)
    order = labelled[np.argsort(label[labelled], kind="stable")]
    starts = np.concatenate([[0], np.cumsum(np.bincount(label[labelled], minlength=count))])
    rank[order] = np.arange(len(order)) - np.repeat(starts[:-1], np.diff(starts))
    return rank


def decompose(A: sparse.csr_array, B: sparse.csr_array) -> tuple[Subsystem, ...]:
    """Split the states into independent subsystems (coupled through A or shared actuators).

    Two states belong to one subsystem when they are linked by a chain of non-zero
    off-diagonal entries of A or of actuators that act on both. The blocks A_i and B_i are
    small dense arrays.
    """
    A, B = sparse.csr_array(A), sparse.csr_array(B)  # dense input is accepted too
    n_p = A.shape[0]
    labels, actuator_labels = coupling_components(A, B)
    count = int(labels.max(initial=-1)) + 1
    states_of = np.split(np.argsort(labels, kind="stable"),
                         np.cumsum(np.bincount(labels, minlength=count))[:-1])
    reaching = np.diff(B.tocsc().indptr) > 0  # actuators that act on some POI
    acting = np.flatnonzero(reaching)
    acting = acting[np.argsort(actuator_labels[acting], kind="stable")]
    actuators_of = np.split(acting, np.cumsum(np.bincount(actuator_labels[acting],
                                                          minlength=count))[:count - 1])
    blocks_A = _blocks(A, labels, labels, count)
    blocks_B = _blocks(B, labels, np.where(reaching, actuator_labels, -1), count)
    subsystems = [Subsystem(index=index, states=states_of[index].astype(np.int64),
                            actuators=actuators_of[index].astype(np.int64),
                            A=blocks_A[index], B=blocks_B[index])
                  for index in range(count)]
    assert sum(len(s.states) for s in subsystems) == n_p
    return tuple(subsystems)


def build_scenario(config: ScenarioConfig | None = None, seed: int = 0) -> Scenario:
    """Deploy nodes with a seeded generator and build the system matrices.

    Parameters
    ----------
    config
        The configuration; Table I when omitted.
    seed
        Seed of :func:`numpy.random.default_rng`; the same seed gives the same scenario.
    """
    config = config or ScenarioConfig()
    rng = np.random.default_rng(seed)
    side = config.roi
    poi_xy = rng.uniform(0.0, side, size=(config.n_p, 2))
    sensor_xy = rng.uniform(0.0, side, size=(config.n_s, 2))
    actuator_xy = rng.uniform(0.0, side, size=(config.n_a, 2))
    eta = rng.uniform(config.eta_min, config.eta_max, size=config.n_a)
    if config.deployment == "covered":
        sensor_xy = _cover(rng, poi_xy, sensor_xy, config.r_s, side)
        actuator_xy = _cover(rng, poi_xy, actuator_xy, config.r_a, side)
    A, B, C = system_matrices(config, poi_xy, sensor_xy, actuator_xy)
    return Scenario(
        config=config,
        seed=seed,
        poi_xy=poi_xy,
        sensor_xy=sensor_xy,
        actuator_xy=actuator_xy,
        eta=eta,
        A=A,
        B=B,
        C=C,
        subsystems=decompose(A, B),
    )
