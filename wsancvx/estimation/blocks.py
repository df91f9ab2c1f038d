"""Independent blocks of the estimation coupling and the block-stored covariance.

Blocks
    Two POIs belong to one estimation block when a chain of links joins them: an
    off-diagonal non-zero of A (their dynamics are coupled), a sensor that reads both (a
    shared row of C) or an actuator that acts on both (a shared column of B). The blocks are
    the connected components of that graph (:func:`estimation_blocks`). Errors of different
    blocks are independent — no dynamics, no reading and no input joins them, Q and R are
    diagonal — so the covariance of the whole state is block diagonal over them and is stored
    as one dense matrix per block (:class:`BlockCovariance`): memory grows with Σ n_b², not
    n_p². Every block is a union of the scenario's subsystems (they are the components of the
    A and B links alone), so the federated filter's master fusion, which runs per subsystem,
    never crosses a block.

Matrices
    The helpers accept A, B and C as dense arrays or as :mod:`scipy.sparse` matrices.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from wsancvx.scenario.deployment import Scenario
from wsancvx.typing import FloatArray, IntArray

__all__ = ["BlockCovariance", "as_dense", "estimation_blocks", "nonzero_pattern"]


def as_dense(M: Any) -> FloatArray:
    """``M`` as a dense float array (a scipy.sparse matrix is expanded; use on small blocks)."""
    return np.asarray(M.toarray() if sparse.issparse(M) else M, dtype=float)


def nonzero_pattern(M: Any) -> tuple[IntArray, IntArray]:
    """Row and column indices of the non-zeros of a dense or sparse matrix (row-major)."""
    if sparse.issparse(M):
        coo = sparse.coo_array(M)
        keep = coo.data != 0
        rows, cols = coo.row[keep], coo.col[keep]
        order = np.lexsort((cols, rows))
        return rows[order].astype(np.int64), cols[order].astype(np.int64)
    rows, cols = np.nonzero(np.asarray(M))
    return rows.astype(np.int64), cols.astype(np.int64)


def estimation_blocks(scenario: Scenario) -> tuple[IntArray, ...]:
    """The independent blocks of the estimation coupling (module docstring).

    Returns
    -------
    One sorted array of POI indices per block, blocks ordered by their lowest POI; every POI
    is in exactly one block.
    """
    n_p, n_s, n_a = scenario.n_p, scenario.C.shape[0], scenario.B.shape[1]
    a_row, a_col = nonzero_pattern(scenario.A)
    off = a_row != a_col
    c_row, c_col = nonzero_pattern(scenario.C)  # sensor, POI
    b_row, b_col = nonzero_pattern(scenario.B)  # POI, actuator
    head = np.concatenate([a_row[off], c_col, b_row])
    tail = np.concatenate([a_col[off], n_p + c_row, n_p + n_s + b_col])
    size = n_p + n_s + n_a
    graph = sparse.coo_array((np.ones(len(head)), (head, tail)), shape=(size, size))
    _, labels = connected_components(graph, directed=False)
    poi_labels = labels[:n_p]
    # Renumber by lowest POI: np.unique's first occurrences are exactly those.
    _, first, inverse = np.unique(poi_labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    block_of = rank[inverse]
    order = np.argsort(block_of, kind="stable")
    bounds = np.searchsorted(block_of[order], np.arange(len(first) + 1))
    return tuple(order[bounds[b]:bounds[b + 1]].astype(np.int64) for b in range(len(first)))


@dataclass(frozen=True)
class BlockCovariance:
    """A symmetric n × n covariance that is block diagonal over disjoint index sets.

    Attributes
    ----------
    n
        Dimension of the full matrix.
    states
        The index set of each block (global indices; together a partition of 0..n−1).
    blocks
        The dense covariance of each block, in the order of its ``states``.

    Notes
    -----
    Nothing here forms the n × n matrix except :meth:`toarray` (and ``np.asarray``, which
    calls it), meant for small networks and tests; :meth:`diagonal`, :meth:`trace`,
    :meth:`block` and :meth:`submatrix` work on the blocks.
    """

    n: int
    states: tuple[IntArray, ...]
    blocks: tuple[FloatArray, ...]

    @property
    def shape(self) -> tuple[int, int]:
        """(n, n)."""
        return (self.n, self.n)

    @property
    def T(self) -> BlockCovariance:
        """The transpose (block by block)."""
        return BlockCovariance(self.n, self.states, tuple(P.T for P in self.blocks))

    def __iter__(self) -> Iterator[tuple[IntArray, FloatArray]]:
        """(states, covariance) of each block."""
        return iter(zip(self.states, self.blocks, strict=True))

    def __len__(self) -> int:
        return len(self.blocks)

    def diagonal(self) -> FloatArray:
        """The error variances of all n states."""
        out = np.zeros(self.n)
        for states, P in self:
            out[states] = np.diagonal(P)
        return out

    def trace(self) -> float:
        """Sum of the error variances."""
        return float(sum(np.trace(P) for P in self.blocks))

    def submatrix(self, index: Sequence[int] | IntArray) -> FloatArray:
        """The dense covariance of the states ``index`` (in that order); cross-block terms
        are 0."""
        index = np.asarray(index, dtype=np.int64)
        block_of, position = self._locate()
        out = np.zeros((len(index), len(index)))
        for b in np.unique(block_of[index]):
            mine = np.flatnonzero(block_of[index] == b)
            local = position[index[mine]]
            out[np.ix_(mine, mine)] = self.blocks[b][np.ix_(local, local)]
        return out

    def block(self, state: int) -> tuple[IntArray, FloatArray]:
        """The block holding ``state``: its states and covariance."""
        block_of, _ = self._locate()
        b = int(block_of[state])
        return self.states[b], self.blocks[b]

    def toarray(self) -> FloatArray:
        """The full n × n matrix (dense: small networks only)."""
        out = np.zeros((self.n, self.n))
        for states, P in self:
            out[np.ix_(states, states)] = P
        return out

    def __array__(self, dtype: Any = None, copy: Any = None) -> FloatArray:
        full = self.toarray()
        return full if dtype is None else full.astype(dtype)

    def __sub__(self, other: Any) -> FloatArray:
        """Dense difference (small networks and tests)."""
        return np.asarray(self.toarray() - np.asarray(other), dtype=float)

    def __rsub__(self, other: Any) -> FloatArray:
        return np.asarray(np.asarray(other) - self.toarray(), dtype=float)

    def __getitem__(self, key: Any) -> Any:
        """NumPy indexing of the full matrix (forms it: small networks and tests)."""
        return self.toarray()[key]

    def _locate(self) -> tuple[IntArray, IntArray]:
        block_of = np.empty(self.n, dtype=np.int64)
        position = np.empty(self.n, dtype=np.int64)
        for b, states in enumerate(self.states):
            block_of[states] = b
            position[states] = np.arange(len(states))
        return block_of, position

    def nbytes(self) -> int:
        """Bytes held by the blocks (against 8 n² for the dense matrix)."""
        return int(sum(P.nbytes for P in self.blocks))
