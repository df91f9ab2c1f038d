"""Subsystems of Section IV-A as batched arrays: one stack of equal-sized blocks per size class.

The κ subsystems are independent, so the distributed algorithm runs on all of them at once.
Subsystems are grouped by their size rounded up to a power of two; inside a class every
subsystem is padded to that size with inert actuators (box [0, 0], no rows, no peers), so a
network of thousands of actuators is a handful of batched array operations per iteration,
never a Python loop over actuators.

A subsystem is a connected component of the graph whose nodes are the POIs and the
actuators, linked by the off-diagonal non-zeros of A, the non-zeros of B and the supports of
the delay rows. For instances built from a scenario this is exactly
:func:`wsancvx.scenario.decompose` (both read the graph from
:func:`wsancvx.scenario.coupling.coupling_components`); an actuator that reaches no POI is
a subsystem of its own.
"""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import sparse

from wsancvx.problem import PrimalProblem
from wsancvx.scenario.coupling import coupling_components
from wsancvx.typing import BoolArray, FloatArray, IntArray


@dataclass(frozen=True)
class SizeClass:
    """The subsystems of one padded size, stacked.

    Attributes
    ----------
    n
        Padded number of actuators per subsystem.
    sub
        Subsystem ids (S).
    gidx
        Global actuator index of each slot (S × n), -1 for padding.
    real
        Whether a slot holds an actuator (S × n).
    size
        Actual number of actuators |𝒜_i| (S).
    P
        B_i'B_i + α Δ k_p I (S × n × n), identity on padding.
    D
        Curvature of each actuator's local quadratic model (S × n): P_jj where the subsystem's
        P is strictly diagonally dominant (parallel exact coordinate minimisation, a
        contraction), else the Gershgorin bound P_jj + Σ_k |P_jk| (a majoriser, monotone).
    jacobi
        Which of the two models each subsystem uses (S).
    col_nnz
        Non-zeros of each actuator's column of B (S × n): what it sends at set-up.
    """

    n: int
    sub: IntArray
    gidx: IntArray
    real: BoolArray
    size: IntArray
    P: FloatArray
    D: FloatArray
    jacobi: BoolArray
    col_nnz: IntArray

    @property
    def S(self) -> int:
        """Number of subsystems in the class."""
        return len(self.sub)


@dataclass(frozen=True)
class Layout:
    """The decomposition of one topology into batched size classes.

    Attributes
    ----------
    key
        Hash of what the layout depends on (supports of A and B, B, α Δ k_p, row supports).
    label
        Subsystem of each actuator (n_a).
    state_label
        Subsystem of each POI, -1 for POIs no actuator reaches (n_p).
    classes
        The size classes.
    act_class, act_spos, act_local
        Where each actuator sits: class, position in the class, slot.
    n_sub
        Number of subsystems κ (with at least one actuator).
    sizes
        |𝒜_i| of each subsystem (n_sub).
    n_jacobi
        How many subsystems use the exact (Jacobi) inner model; the others majorise.
    setup_counts
        The set-up exchange's ledger counters (sent messages, sent floats, received
        messages, received floats) per actuator (4 × n_a); see :func:`setup_counts`.
    """

    key: str
    label: IntArray
    state_label: IntArray
    classes: tuple[SizeClass, ...]
    act_class: IntArray
    act_spos: IntArray
    act_local: IntArray
    n_sub: int
    sizes: IntArray
    n_jacobi: int
    setup_counts: IntArray


@dataclass(frozen=True)
class RowGroups:
    """Some delay rows of one instance (by default the multi-actuator ones), grouped by
    subsystem.

    Single-actuator rows are local bounds (:attr:`PrimalProblem.box`) and are not iterated
    by ``lda``; ``lda-paper`` iterates every row.

    Attributes
    ----------
    rows
        Indices of the delay rows, ascending.
    ptr, order
        Subsystem s holds the rows ``rows[order[ptr[s]:ptr[s + 1]]]`` (ascending).
    """

    rows: IntArray
    ptr: IntArray
    order: IntArray

    def slots(self) -> tuple[IntArray, IntArray]:
        """Subsystem of each row (by position in :attr:`rows`) and its slot among that
        subsystem's rows."""
        counts = np.diff(self.ptr)
        sub, slot = np.empty(len(self.rows), dtype=np.int64), np.empty(len(self.rows),
                                                                      dtype=np.int64)
        sub[self.order] = np.repeat(np.arange(len(counts)), counts)
        slot[self.order] = np.arange(len(self.rows)) - self.ptr[sub[self.order]]
        return sub, slot


@njit(cache=True)
def _group_rows(label: IntArray, indptr: IntArray, cols: IntArray, rows: IntArray,
                n_sub: int) -> tuple[IntArray, IntArray, bool]:
    """Rows grouped by the subsystem of their first actuator (CSR pointer and order);
    whether each row lies inside that subsystem (one pass over their CSR entries)."""
    ptr = np.zeros(n_sub + 1, dtype=np.int64)
    fits = True
    for pos in range(rows.shape[0]):
        r = rows[pos]
        s = label[cols[indptr[r]]]
        ptr[s + 1] += 1
        for e in range(indptr[r] + 1, indptr[r + 1]):
            fits = fits and label[cols[e]] == s
    for s in range(n_sub):
        ptr[s + 1] += ptr[s]
    fill = ptr[:-1].copy()
    order = np.empty(rows.shape[0], dtype=np.int64)
    for pos in range(rows.shape[0]):
        s = label[cols[indptr[rows[pos]]]]
        order[fill[s]] = pos
        fill[s] += 1
    return ptr, order, fits


def group_rows(layout: Layout, problem: PrimalProblem, rows: IntArray | None = None
               ) -> tuple[RowGroups, bool]:
    """Delay rows grouped on the layout (the multi-actuator ones unless ``rows`` is given,
    each with at least one actuator); whether they all fit in it."""
    indptr, cols, _, _ = problem.delay_csr
    if rows is None:
        rows = np.flatnonzero(np.diff(indptr) > 1)
    rows = np.asarray(rows, dtype=np.int64)
    ptr, order, fits = _group_rows(layout.label, indptr, cols, rows, layout.n_sub)
    return RowGroups(rows, ptr, order), fits


def structure_key(problem: PrimalProblem, rows: IntArray | None = None) -> str:
    """Hash of the topology (and, when given, of the supports of some delay rows)."""
    digest = hashlib.sha1()
    digest.update(np.asarray(problem.B.shape, dtype=np.int64).tobytes())
    for part in (problem.A.indptr, problem.A.indices, problem.B.indptr, problem.B.indices):
        digest.update(np.asarray(part, dtype=np.int64).tobytes())  # A's support, B's support
    digest.update(problem.B.data.tobytes())
    digest.update(np.float64(problem.alpha * problem.energy_weight).tobytes())
    if rows is not None and len(rows):
        assert problem.delay is not None
        position, cols, _ = problem.delay.entries_of(np.asarray(rows, dtype=np.int64))
        digest.update(np.int64(len(rows)).tobytes())
        digest.update(position.tobytes())
        digest.update(cols.tobytes())
    return digest.hexdigest()


def _labels(problem: PrimalProblem, rows: IntArray) -> tuple[IntArray, IntArray, int]:
    """Connected components over POIs and actuators (see the module docstring)."""
    extra = None
    if len(rows):
        assert problem.delay is not None
        r, j, _ = problem.delay.entries_of(np.asarray(rows, dtype=np.int64))
        extra = (problem.delay.poi[rows][r], j)
    poi_comp, act_comp = coupling_components(problem.A, problem.B, extra)
    # Renumber so that subsystems are the components holding actuators, in actuator order.
    uniq, first = np.unique(act_comp, return_index=True)
    order = uniq[np.argsort(first)]
    remap = np.full(max(poi_comp.max(initial=0), act_comp.max(initial=0)) + 1, -1,
                    dtype=np.int64)
    remap[order] = np.arange(len(order))
    return remap[act_comp], remap[poi_comp], len(order)


#: Extra padded cells (S × (n_big² - n_small²)) worth one more size class: a class costs
#: a fixed number of array operations per iteration, so small classes are merged upward.
MERGE_CELLS = 30_000


def _class_sizes(counts: IntArray) -> IntArray:
    """Padded size of each subsystem: a power of two, small classes merged into larger ones."""
    padded = 1 << np.ceil(np.log2(np.maximum(counts, 1))).astype(np.int64)
    sizes = sorted(set(padded.tolist()))
    for small, big in itertools.pairwise(sizes):
        members = padded == small
        if int(members.sum()) * (big * big - small * small) <= MERGE_CELLS:
            padded[members] = big
    return padded


def setup_counts(B: FloatArray | sparse.sparray, label: IntArray) -> IntArray:
    """The set-up exchange of a topology, counted per actuator (4 × n_a, the ledger's order).

    Each actuator j sends each coupled neighbour k (b_j'b_k != 0: they share a POI) the
    entries of its column b_j on the POIs they share — all that k needs for its entry
    P_kj = b_k'b_j; the rest of b_j is of no use to k. The head of a subsystem of two or
    more (its first actuator) forms P_i for the dual step, so each other member sends it
    its whole column instead (one message, whether or not the head is a neighbour).
    """
    n_a = B.shape[1]
    Bs = sparse.csc_matrix(B)
    gram = (Bs.T @ Bs).tocsr()
    support = (Bs != 0).astype(np.int64)
    shared = (support.T @ support).tocsr()  # POIs each pair shares
    coupled = (gram != 0).astype(np.int64).multiply(shared).tocsr()
    coupled.setdiag(0)
    coupled.eliminate_zeros()
    pairs = coupled.tocoo()
    col_nnz = np.asarray(support.sum(axis=0)).ravel()
    first = np.full(int(label.max(initial=-1)) + 1, n_a, dtype=np.int64)
    np.minimum.at(first, label, np.arange(n_a))
    head = first[label]
    # a member's message to its head carries its whole column instead of the shared part
    members = np.flatnonzero(head != np.arange(n_a))
    keep = pairs.col != head[pairs.row]
    senders = np.concatenate([pairs.row[keep], members]).astype(np.int64)
    receivers = np.concatenate([pairs.col[keep], head[members]]).astype(np.int64)
    floats = np.concatenate([pairs.data[keep], col_nnz[members]]).astype(np.int64)
    return np.stack([np.bincount(senders, minlength=n_a),
                     np.bincount(senders, floats, minlength=n_a),
                     np.bincount(receivers, minlength=n_a),
                     np.bincount(receivers, floats, minlength=n_a)]).astype(np.int64)


def build_layout(problem: PrimalProblem, rows: IntArray, key: str) -> Layout:
    """Decompose and stack the subsystems (cached by the caller on ``key``)."""
    label, state_label, n_sub = _labels(problem, rows)
    members = np.argsort(label, kind="stable")
    counts = np.bincount(label, minlength=n_sub)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    padded = _class_sizes(counts)
    G = sparse.coo_array(problem.B.T @ problem.B)
    col_nnz_all = np.bincount(problem.B.indices, minlength=problem.n_a)
    weight = problem.alpha * problem.energy_weight
    classes = []
    n_a = problem.n_a
    act_class = np.zeros(n_a, dtype=np.int64)
    act_spos = np.zeros(n_a, dtype=np.int64)
    act_local = np.zeros(n_a, dtype=np.int64)
    for cls_index, n in enumerate(np.unique(padded)):
        subs = np.flatnonzero(padded == n)
        S = len(subs)
        local = np.arange(n)
        real = local[None, :] < counts[subs][:, None]
        pos = np.minimum(starts[subs][:, None] + local[None, :], n_a - 1)
        gidx = np.where(real, members[pos], -1)
        P = np.tile(np.eye(n), (S, 1, 1))
        flat = gidx[real]
        s_of, j_of = np.nonzero(real)
        act_class[flat] = cls_index
        act_spos[flat] = s_of
        act_local[flat] = j_of
        in_class = np.zeros(n_a, dtype=bool)
        in_class[flat] = True
        _fill_gram(P, G, in_class, act_spos, act_local, real, weight)
        Pd = np.diagonal(P, axis1=1, axis2=2)
        off_sum = np.abs(P).sum(axis=2) - np.abs(Pd)
        jacobi = np.all(off_sum < Pd, axis=1)
        D = np.where(jacobi[:, None], Pd, Pd + off_sum)
        col_nnz = np.where(real, col_nnz_all[np.maximum(gidx, 0)], 0)
        classes.append(SizeClass(int(n), subs.astype(np.int64), gidx.astype(np.int64), real,
                                 counts[subs].astype(np.int64), P, D, jacobi,
                                 col_nnz.astype(np.int64)))
    return Layout(key, label, state_label, tuple(classes), act_class, act_spos, act_local,
                  n_sub, counts.astype(np.int64), sum(int(c.jacobi.sum()) for c in classes),
                  setup_counts(problem.B, label))


def _fill_gram(P: FloatArray, G: sparse.coo_array, in_class: BoolArray, spos: IntArray,
               local: IntArray, real: BoolArray, weight: float) -> None:
    """P[s, :k, :k] = G_s + w I for each subsystem s of a class (G = B'B; padding keeps
    its identity rows), scattered from G's entries at once rather than block by block."""
    s_real, l_real = np.nonzero(real)
    P[s_real, l_real, l_real] = 0.0
    mine = in_class[G.row]  # G couples actuators of one subsystem only
    rows, cols = G.row[mine], G.col[mine]
    P[spos[rows], local[rows], local[cols]] = G.data[mine]
    P[s_real, l_real, l_real] += weight


class LayoutCache:
    """Layouts by topology; a new entry means the set-up exchange has to happen again."""

    def __init__(self) -> None:
        self._layouts: dict[str, Layout] = {}
        # The last topology's arrays and key: a closed loop passes the same A and B objects
        # every step (instances are immutable), so hashing them again is skipped.
        self._last: tuple[FloatArray, FloatArray, float, str] | None = None

    def _key(self, problem: PrimalProblem) -> str:
        weight = problem.alpha * problem.energy_weight
        last = self._last
        if last is not None and last[0] is problem.A and last[1] is problem.B and \
                last[2] == weight:
            return last[3]
        key = structure_key(problem)
        self._last = (problem.A, problem.B, weight, key)
        return key

    def get(self, problem: PrimalProblem) -> tuple[Layout, RowGroups, bool]:
        """The layout for this instance, its multi-actuator rows, and whether it is new."""
        key = self._key(problem)
        layout = self._layouts.get(key)
        fresh = layout is None
        if layout is None:
            layout = build_layout(problem, np.zeros(0, dtype=np.int64), key)
            self._layouts[key] = layout
        groups, fits = group_rows(layout, problem)
        if fits:
            return layout, groups, fresh
        # Rows that join subsystems of the topology (only hand-made instances do that).
        key = structure_key(problem, groups.rows)
        merged = self._layouts.get(key)
        if merged is None:
            merged = build_layout(problem, groups.rows, key)
            self._layouts[key] = merged
            fresh = True
        groups, fits = group_rows(merged, problem)
        assert fits, "a layout built with the rows holds them"
        return merged, groups, fresh
