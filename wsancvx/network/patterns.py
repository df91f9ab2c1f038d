"""LDA's per-round message pattern, as :class:`~wsancvx.network.rounds.Message` lists.

The counts follow the communication ledger of ``lda`` message for message (phases
``setup``, ``inner``, ``outer``; see ``wsancvx/solvers/lda/ledger.py`` and the counting in
``kernel.py``), so the frames a round carries can be checked against the ledger:

``setup`` (once per topology)
    each actuator j sends each coupled neighbour k (b_j'b_k != 0: they share a POI) the
    entries of its column of B on the POIs they share, and the head of its subsystem its
    whole column (``column_nnz[j]`` floats; one message, also when the head is a
    neighbour);
``inner`` (one round per inner iteration)
    each actuator sends its tentative output (1 float) to each coupled neighbour (not to
    the other actuators of its subsystem: their entries of P are 0);
``outer`` (one exchange per outer iteration, two rounds)
    *uplink*: each member sends its bundle, ``rows[j] + bundle_fixed_floats`` floats (its
    row terms plus its output, curvature, gradient, bound status and its shares of J and
    of the dual bound), to the head; *downlink*: the head answers each member with the
    multipliers of the rows it appears in (``rows[j]`` floats), or a stop notice (0 floats).

``setup_messages`` and ``inner_messages`` take the instance's ``B`` (keyword): the network
knows positions, not which POIs each actuator reaches, and the coupling comes from B.

A subsystem is given as its actuators in ascending order; its head is the first (the
layout's slot 0, see ``wsancvx/solvers/lda/layout.py``). Messages are ready after the
sender's update (:attr:`NetworkConfig.actuator_update_s`), except the setup exchange,
whose data need no computation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import sparse

from wsancvx.network.rounds import Message
from wsancvx.network.topology import Network
from wsancvx.scenario import Scenario
from wsancvx.typing import BoolArray, FloatArray, IntArray

#: Floats of an inner-round message: the sender's tentative output u_j.
INNER_FLOATS = 1
#: Floats of an outer bundle besides the member's row terms (LDA's ``bundle_fixed_floats``;
#: the LDA integration passes its own constant, this default only mirrors it).
BUNDLE_FIXED_FLOATS = 6


def subsystem_actuators(scenario: Scenario) -> tuple[IntArray, ...]:
    """Actuators of each subsystem of a scenario, ascending (head first); subsystems that
    no actuator reaches are left out."""
    return tuple(np.sort(sub.actuators).astype(np.int64) for sub in scenario.subsystems
                 if len(sub.actuators))


def _ready(network: Network, compute: bool) -> float:
    return float(network.config.actuator_update_s) if compute else 0.0


def _coupled(B: FloatArray | sparse.sparray) -> tuple[IntArray, BoolArray]:
    """POIs each pair of actuators shares, and which pairs are coupled (b_j'b_k != 0, the
    off-diagonal non-zeros of the Gram matrix that LDA's inner update reads)."""
    B = B.toarray() if isinstance(B, sparse.sparray) else np.asarray(B, dtype=np.float64)
    support = (B != 0).astype(np.int64)
    coupled = (B.T @ B) != 0
    np.fill_diagonal(coupled, False)
    return support.T @ support, coupled


def _to_neighbours(network: Network, groups: Sequence[IntArray], coupled: BoolArray,
                   floats: IntArray, ready_s: float) -> list[Message]:
    """Each actuator of each group to each coupled actuator of its group (ascending),
    ``floats[j]`` floats from j."""
    out = []
    for group in groups:
        for j in group:
            for peer in group:
                if peer != j and coupled[j, peer]:
                    out.append(Message(network.actuator(int(j)), network.actuator(int(peer)),
                                       int(floats[j]), ready_s))
    return out


def setup_messages(network: Network, groups: Sequence[IntArray],
                   column_nnz: IntArray, *, B: FloatArray) -> list[Message]:
    """The set-up exchange: shared column entries to each neighbour, the column to the head.

    Parameters
    ----------
    network
        The network.
    groups
        Actuators of each subsystem (ascending; the head first).
    column_nnz
        Non-zeros of each actuator's column of B (indexed by actuator).
    B
        The actuator-to-POI matrix (n_p × n_a, the instance's ``B``) that defines the
        coupling (the network knows positions, not which POIs an actuator reaches).
    """
    column_nnz = np.asarray(column_nnz, dtype=np.int64)
    shared, coupled = _coupled(B)
    out = []
    for group in groups:
        head = int(group[0])
        for j in group:
            for peer in group:
                if peer == j or not (coupled[j, peer] or peer == head):
                    continue
                floats = column_nnz[j] if peer == head else shared[j, peer]
                out.append(Message(network.actuator(int(j)), network.actuator(int(peer)),
                                   int(floats), 0.0))
    return out


def inner_messages(network: Network, groups: Sequence[IntArray],
                   active: Sequence[bool] | None = None, *,
                   B: FloatArray) -> list[Message]:
    """One inner round: every actuator's output to each of its coupled neighbours.

    Parameters
    ----------
    network
        The network.
    groups
        Actuators of each subsystem (ascending).
    active
        Which subsystems take part in this round (a subsystem that has stopped sends
        nothing); all when omitted.
    B
        The actuator-to-POI matrix (n_p × n_a, the instance's ``B``) that defines the
        coupling (the network knows positions, not which POIs an actuator reaches).
    """
    chosen = _select(groups, active)
    floats = np.full(network.n_a, INNER_FLOATS, dtype=np.int64)
    _, coupled = _coupled(B)
    return _to_neighbours(network, chosen, coupled, floats, _ready(network, True))


def outer_uplink(network: Network, groups: Sequence[IntArray], rows: IntArray,
                 active: Sequence[bool] | None = None,
                 bundle_fixed_floats: int = BUNDLE_FIXED_FLOATS) -> list[Message]:
    """The first half of an outer exchange: each member's bundle to its head.

    Parameters
    ----------
    network
        The network.
    groups
        Actuators of each subsystem (ascending; the head first).
    rows
        Delay rows each actuator appears in (its row terms), indexed by actuator.
    active
        Which subsystems take part; all when omitted.
    bundle_fixed_floats
        Floats of a bundle besides the row terms.
    """
    rows = np.asarray(rows, dtype=np.int64)
    ready = _ready(network, True)
    return [Message(network.actuator(int(j)), network.actuator(int(group[0])),
                    int(rows[j]) + int(bundle_fixed_floats), ready)
            for group in _select(groups, active) for j in group[1:]]


def outer_downlink(network: Network, groups: Sequence[IntArray], rows: IntArray,
                   active: Sequence[bool] | None = None,
                   stop: Sequence[bool] | None = None) -> list[Message]:
    """The second half: the head's multipliers (or stop notice) to each member.

    Parameters
    ----------
    network
        The network.
    groups
        Actuators of each subsystem (ascending; the head first).
    rows
        Delay rows each actuator appears in, indexed by actuator.
    active
        Which subsystems take part; all when omitted.
    stop
        Per subsystem (of ``groups``), whether the head sends the stop notice (0 floats)
        instead of multipliers; none when omitted.
    """
    rows = np.asarray(rows, dtype=np.int64)
    ready = _ready(network, True)
    stops = [False] * len(groups) if stop is None else list(stop)
    out = []
    for i, group in enumerate(groups):
        if active is not None and not active[i]:
            continue
        for j in group[1:]:
            floats = 0 if stops[i] else int(rows[j])
            out.append(Message(network.actuator(int(group[0])), network.actuator(int(j)),
                               floats, ready))
    return out


def _select(groups: Sequence[IntArray], active: Sequence[bool] | None) -> list[IntArray]:
    if active is None:
        return list(groups)
    return [g for g, a in zip(groups, active, strict=True) if a]
