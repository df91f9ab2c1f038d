"""The coupling graph of a network: which POIs and actuators belong together.

One subsystem of Section IV-A is a connected component of the graph whose nodes are the
POIs and the actuators, linked by the off-diagonal non-zeros of A (POI–POI), the non-zeros
of B (POI–actuator) and, where a problem has them, extra POI–actuator links (the supports
of its delay rows). The scenario's decomposition and LDA's layout both read it from here.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from wsancvx.typing import FloatArray, IntArray


def coupling_components(A: FloatArray | sparse.sparray, B: FloatArray | sparse.sparray,
                        extra: tuple[IntArray, IntArray] | None = None
                        ) -> tuple[IntArray, IntArray]:
    """Component labels of the POIs and of the actuators in the coupling graph.

    Parameters
    ----------
    A, B
        System and input matrices (n_p × n_p, n_p × n_a), dense or sparse.
    extra
        Further links as (POI indices, actuator indices).

    Returns
    -------
    poi_labels, actuator_labels
        One label per POI and per actuator, from one numbering: components are numbered in
        the order of their lowest POI, then (components without POIs: actuators that reach
        nothing) of their actuator.
    """
    n_p, n_a = B.shape
    a = _support(A)
    off = a.row != a.col
    b = _support(B)
    heads = [a.row[off], b.row]
    tails = [a.col[off], n_p + b.col]
    if extra is not None:
        heads.append(np.asarray(extra[0], dtype=np.int64))
        tails.append(n_p + np.asarray(extra[1], dtype=np.int64))
    head = np.concatenate(heads).astype(np.int64)
    tail = np.concatenate(tails).astype(np.int64)
    graph = sparse.coo_matrix((np.ones(len(head)), (head, tail)), shape=(n_p + n_a,) * 2)
    _, labels = connected_components(graph, directed=False)
    labels = labels.astype(np.int64)
    return labels[:n_p], labels[n_p:]


def _support(matrix: FloatArray | sparse.sparray) -> sparse.coo_array:
    """The non-zero pattern of a dense or sparse matrix, as COO (explicit zeros dropped)."""
    if sparse.issparse(matrix):
        coo = sparse.coo_array(matrix)
        keep = coo.data != 0
        return sparse.coo_array((np.ones(int(keep.sum())), (coo.row[keep], coo.col[keep])),
                                shape=coo.shape)
    return sparse.coo_array(np.asarray(matrix) != 0)
