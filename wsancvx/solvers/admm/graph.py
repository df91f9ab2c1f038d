"""The coupling graph of ``admm``: blocks (POIs and multi-actuator delay rows) and their links.

A *block* is one coupling constraint of the consensus formulation: a POI p with at least one
actuator (its sum z_p = Σ_j B_pj u_j enters the control error) or a delay row i with two or
more actuators (its sum Σ_j coef_ij / u_j² must stay within the row's budget). Each block is
*owned* by its member of lowest index, which keeps the block's copies of its members'
outputs, their duals and penalties; the other members exchange values with the owner only.
An *entry* is one (block, member) pair; a *link* is one (member, owner) pair with
member ≠ owner, and carries the values of every block of that owner the member is in, as one
message each way.

Single-actuator delay rows are local bounds (:attr:`PrimalProblem.box`) and need no block.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from wsancvx.problem import PrimalProblem
from wsancvx.typing import FloatArray, IntArray


@dataclass(frozen=True)
class Graph:
    """Blocks, entries and links of one instance (arrays, vectorised over entries).

    Attributes
    ----------
    n_poi
        Number of POI blocks; blocks ``[0, n_poi)`` are POIs, the rest delay rows.
    poi
        The POI of each POI block.
    rows
        The delay row of each row block.
    size
        Members per block (N_b).
    owner
        Owning actuator of each block.
    e_block, e_act, e_coef
        Block, actuator and coefficient (B_pj or coef_ij) of each entry; POI entries first.
    e_link
        Link of each entry, -1 where the member owns the block.
    link_member, link_owner
        Both ends of each link.
    link_floats
        Entries carried by each link (values per message).
    in_row
        Actuators with at least one row entry (solved by the scalar Newton method).
    """

    n_poi: int
    poi: IntArray
    rows: IntArray
    size: IntArray
    owner: IntArray
    e_block: IntArray
    e_act: IntArray
    e_coef: FloatArray
    e_link: IntArray
    link_member: IntArray
    link_owner: IntArray
    link_floats: IntArray
    in_row: IntArray

    @property
    def n_blocks(self) -> int:
        """POI blocks and row blocks."""
        return len(self.size)

    @property
    def n_poi_entries(self) -> int:
        """Entries of POI blocks (the first ones)."""
        return int(np.count_nonzero(self.e_block < self.n_poi))


def build_graph(problem: PrimalProblem) -> Graph:
    """The blocks, entries and links of ``problem``."""
    B = sparse.coo_matrix(problem.B)
    keep = B.data != 0
    p_of, j_of, b_of = B.row[keep], B.col[keep], B.data[keep]
    poi, block_of_poi = np.unique(p_of, return_inverse=True)
    indptr, cols, values, _ = problem.delay_csr
    nnz = np.diff(indptr)
    rows = np.flatnonzero(nnz > 1).astype(np.int64)
    entry_row = np.repeat(np.arange(len(nnz)), nnz)
    multi = nnz[entry_row] > 1
    row_block = np.full(len(nnz), -1, dtype=np.int64)
    row_block[rows] = len(poi) + np.arange(len(rows))
    e_block = np.concatenate([block_of_poi, row_block[entry_row[multi]]]).astype(np.int64)
    e_act = np.concatenate([j_of, cols[multi]]).astype(np.int64)
    e_coef = np.concatenate([b_of, values[multi]]).astype(np.float64)
    n_blocks = len(poi) + len(rows)
    size = np.bincount(e_block, minlength=n_blocks).astype(np.int64)
    owner = np.full(n_blocks, problem.n_a, dtype=np.int64)
    np.minimum.at(owner, e_block, e_act)
    e_owner = owner[e_block]
    remote = e_act != e_owner
    pair = e_act * (problem.n_a + 1) + e_owner
    links, inverse = np.unique(pair[remote], return_inverse=True)
    e_link = np.full(len(e_block), -1, dtype=np.int64)
    e_link[remote] = inverse
    return Graph(
        n_poi=len(poi), poi=poi.astype(np.int64), rows=rows, size=size, owner=owner,
        e_block=e_block, e_act=e_act, e_coef=e_coef, e_link=e_link,
        link_member=(links // (problem.n_a + 1)).astype(np.int64),
        link_owner=(links % (problem.n_a + 1)).astype(np.int64),
        link_floats=np.bincount(inverse, minlength=len(links)).astype(np.int64),
        in_row=np.unique(cols[multi]).astype(np.int64),
    )


def neighbours(graph: Graph, n_a: int) -> IntArray:
    """Number of distinct actuators each actuator exchanges messages with."""
    ends = np.concatenate([graph.link_member, graph.link_owner])
    other = np.concatenate([graph.link_owner, graph.link_member])
    pairs = np.unique(ends * (n_a + 1) + other)
    return np.bincount(pairs // (n_a + 1), minlength=n_a).astype(np.int64)


__all__ = ["Graph", "build_graph", "neighbours"]
