"""The communication ledger: every value an actuator sends or receives in one control step.

Counts are incremented by the running algorithm at the moment a message is handed to the
channel (sent) and at the moment the channel delivers it (received); nothing here is
derived from a formula. A lost message counts as sent, not as received.

Phases
------
``setup``
    Once per topology: each actuator sends the non-zeros of its column of B to the other
    actuators of its subsystem (for its row of the Gram matrix, and for the head's dual
    step).
``inner``
    One round per inner iteration: each actuator sends its tentative output u_j to every
    other actuator of its subsystem.
``outer``
    One round per outer iteration: each member sends its bundle (row terms, curvature,
    bound status, certificate shares) to the head; the head answers with the multipliers of
    the rows the member appears in, or a stop notice. On lossy links these are resent until
    they arrive; every attempt is counted as sent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]

PHASES = ("setup", "inner", "outer")


@dataclass
class _Counters:
    """Per-actuator counters of one phase."""

    sent_messages: IntArray
    sent_floats: IntArray
    received_messages: IntArray
    received_floats: IntArray

    @classmethod
    def zeros(cls, n: int) -> _Counters:
        return cls(*(np.zeros(n, dtype=np.int64) for _ in range(4)))

    def totals(self) -> dict[str, int]:
        return {
            "sent_messages": int(self.sent_messages.sum()),
            "sent_floats": int(self.sent_floats.sum()),
            "received_messages": int(self.received_messages.sum()),
            "received_floats": int(self.received_floats.sum()),
        }


@dataclass
class Ledger:
    """Message and float counts of one control step, per actuator and per phase.

    Parameters
    ----------
    n_a
        Number of actuators.
    """

    n_a: int
    phases: dict[str, _Counters] = field(init=False)
    subsystem_outer: list[int] = field(default_factory=list)
    subsystem_inner: list[int] = field(default_factory=list)
    subsystem_size: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.phases = {phase: _Counters.zeros(self.n_a) for phase in PHASES}

    def send(self, phase: str, sender: IntArray, floats: IntArray | int) -> None:
        """Record one message from each ``sender`` (repeats allowed) carrying ``floats``."""
        counters = self.phases[phase]
        sender = np.asarray(sender, dtype=np.int64).ravel()
        floats_arr = np.broadcast_to(np.asarray(floats, dtype=np.int64), sender.shape).ravel()
        np.add.at(counters.sent_messages, sender, 1)
        np.add.at(counters.sent_floats, sender, floats_arr)

    def receive(self, phase: str, receiver: IntArray, floats: IntArray | int) -> None:
        """Record one delivered message at each ``receiver`` carrying ``floats``."""
        counters = self.phases[phase]
        receiver = np.asarray(receiver, dtype=np.int64).ravel()
        floats_arr = np.broadcast_to(np.asarray(floats, dtype=np.int64), receiver.shape).ravel()
        np.add.at(counters.received_messages, receiver, 1)
        np.add.at(counters.received_floats, receiver, floats_arr)

    def add_counts(
        self,
        phase: str,
        actuators: IntArray,
        sent_messages: IntArray,
        sent_floats: IntArray,
        received_messages: IntArray,
        received_floats: IntArray,
    ) -> None:
        """Add counts accumulated elsewhere (batched per subsystem) for distinct actuators."""
        counters = self.phases[phase]
        for target, value in (
            (counters.sent_messages, sent_messages),
            (counters.sent_floats, sent_floats),
            (counters.received_messages, received_messages),
            (counters.received_floats, received_floats),
        ):
            target[actuators] += value  # no repeats among ``actuators``

    @property
    def messages(self) -> int:
        """All messages sent in this step, every phase."""
        return sum(int(c.sent_messages.sum()) for c in self.phases.values())

    @property
    def n_lambda(self) -> int:
        """n_λ(k) of Fig. 4(c): outer iterations of the slowest subsystem."""
        return max(self.subsystem_outer, default=0)

    @property
    def n_u(self) -> int:
        """n_u(k) of Fig. 4(c): total inner iterations of the slowest subsystem."""
        return max(self.subsystem_inner, default=0)

    def per_actuator(self, key: str) -> IntArray:
        """One counter (e.g. ``"sent_messages"``) summed over phases, per actuator."""
        total = np.zeros(self.n_a, dtype=np.int64)
        for counters in self.phases.values():
            total += getattr(counters, key)
        return total

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form stored in ``SolveResult.extras["ledger"]``."""
        keys = ("sent_messages", "sent_floats", "received_messages", "received_floats")
        return {
            "n_lambda": self.n_lambda,
            "n_u": self.n_u,
            "messages": self.messages,
            "floats": int(sum(int(c.sent_floats.sum()) for c in self.phases.values())),
            "by_phase": {phase: c.totals() for phase, c in self.phases.items()},
            "per_actuator": {key: self.per_actuator(key).tolist() for key in keys},
            "per_actuator_by_phase": {
                phase: {key: getattr(c, key).tolist() for key in keys}
                for phase, c in self.phases.items()
            },
            "subsystems": {
                "size": list(self.subsystem_size),
                "outer": list(self.subsystem_outer),
                "inner": list(self.subsystem_inner),
            },
        }
