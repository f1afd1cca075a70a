"""What a node sent and received, with both clocks and the offset estimate: in memory, and
(``sink``) to the node's session log (:mod:`.sessionlog`, MCAP).

One :class:`WireEntry` per message: ``direction`` (``"in"``/``"out"``), the ``stream`` (the
key's last chunk: cmd, state, ack), ``kind`` and ``seq``, the message's ``send_time`` (the
session's clock), ``local`` (this node's clock when it went out or came in), ``session`` (the
same moment in the session's clock) and the ``offset`` and ``error`` of the estimate then (0
on the Remote, whose clock is the session's).

:func:`seq_gaps` counts the messages lost on one hop: the receiver's gaps in the sender's
sequence numbers.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import NamedTuple

__all__ = ["MAX_GAP", "WireEntry", "WireLog", "seq_gaps"]

MAX_GAP = 1000
"""More numbers missing at once than this are not counted as lost: another sender (a
restarted node numbering from 1 again, a test's injected message), not a loss."""


class WireEntry(NamedTuple):
    direction: str
    stream: str
    kind: str
    seq: int
    send_time: float
    local: float
    session: float
    offset: float
    error: float


class WireLog:
    """The newest ``maxlen`` entries (thread-safe appends: Zenoh callbacks and loops)."""

    def __init__(self, maxlen: int = 1_000_000):
        self.entries: deque[WireEntry] = deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self.sink = None  # sink(entry, msg): the session log, if the node writes one

    def add(self, direction, stream, msg, local, offset=0.0, error=0.0) -> WireEntry:
        e = WireEntry(direction, stream, msg.kind, msg.seq, msg.send_time, local,
                      local + offset, offset, error)
        with self._lock:
            self.entries.append(e)
        if self.sink is not None:
            self.sink(e, msg)
        return e

    def since(self, index: int) -> list[WireEntry]:
        with self._lock:
            return list(self.entries)[index:]

    def __len__(self) -> int:
        return len(self.entries)


def seq_gaps(seqs, max_gap: int = MAX_GAP) -> int:
    """Messages lost between the sequence numbers ``seqs`` that one receiver got from one
    sender (every message the sender puts on the hop has the next number): the numbers
    missing between those received, order and duplicates aside. A jump larger than
    ``max_gap`` is another sender's numbering, not a loss (see :data:`MAX_GAP`); what was lost
    after the last message received cannot be told."""
    s = sorted(set(int(v) for v in seqs))
    return int(sum(d - 1 for d in (b - a for a, b in zip(s, s[1:], strict=False))
                   if d - 1 <= max_gap))
