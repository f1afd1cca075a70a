"""What a node sent and received, with both clocks and the offset estimate: in memory, in the
form a session logger (MCAP, next) writes out.

One :class:`WireEntry` per message: ``direction`` (``"in"``/``"out"``), the ``stream`` (the
key's last chunk: cmd, state, ack), ``kind`` and ``seq``, the message's ``send_time`` (the
session's clock), ``local`` (this node's clock when it went out or came in), ``session`` (the
same moment in the session's clock) and the ``offset`` and ``error`` of the estimate then (0
on the Remote, whose clock is the session's).
"""

from __future__ import annotations

import threading
from collections import deque
from typing import NamedTuple

__all__ = ["WireEntry", "WireLog"]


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

    def add(self, direction, stream, msg, local, offset=0.0, error=0.0) -> WireEntry:
        e = WireEntry(direction, stream, msg.kind, msg.seq, msg.send_time, local,
                      local + offset, offset, error)
        with self._lock:
            self.entries.append(e)
        return e

    def since(self, index: int) -> list[WireEntry]:
        with self._lock:
            return list(self.entries)[index:]

    def __len__(self) -> int:
        return len(self.entries)
