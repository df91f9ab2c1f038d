"""Distributed A-A coordination: subsystem layout, links, ledger, and the two LDA engines.

Used by :mod:`wsancvx.solvers.lda`; see ``docs/lda.md``.
"""

from wsancvx.distributed.channel import Channel
from wsancvx.distributed.ledger import Ledger

__all__ = ["Channel", "Ledger"]
