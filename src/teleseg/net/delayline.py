"""A :class:`~teleseg.net.links.Link` applied on receipt: the link models on a live path.

A live node receives a message over the real transport, then holds it until the link model
says it arrives: at the link's arrival time for the message's send time (in the session's time
base, so the receiver's clock offset must already be corrected), but never before the message
really came. With a ``stream`` link messages leave in send order (like TCP: one that really
came late holds up those behind it), with a ``datagram`` link independently. Pure: the caller
passes the times.
"""

from __future__ import annotations

import heapq

from .links import Link

__all__ = ["DelayLine"]


class DelayLine:
    """Parameters: ``link`` (None: every message is due when it came).

    Attributes: ``n_in``, ``n_out``, ``n_lost`` (dropped by the link), ``n_clamped`` (send
    times that went backwards, fed to the link as the previous one)."""

    def __init__(self, link: Link | None):
        self.link = link
        self._heap: list = []
        self._n = 0
        self._last_send = float("-inf")
        self._last_due = float("-inf")
        self.n_in = self.n_out = self.n_lost = self.n_clamped = 0

    def push(self, message, t_send: float, t_recv: float) -> None:
        """``message`` sent at ``t_send`` came at ``t_recv`` (both in the session's time)."""
        self.n_in += 1
        if self.link is None:
            arrivals = [(t_recv, message)]
        else:
            if t_send < self._last_send:
                self.n_clamped += 1
                t_send = self._last_send
            self._last_send = t_send
            arrivals = self.link.send(t_send, message)
            if not arrivals:
                self.n_lost += 1
        in_order = self.link is not None and self.link.mode == "stream"
        for t_arrive, m in arrivals:
            due = max(t_arrive, t_recv)
            if in_order:  # head-of-line: nothing overtakes a message that came late
                due = self._last_due = max(due, self._last_due)
            self._n += 1
            heapq.heappush(self._heap, (due, self._n, m))

    def pop_due(self, now: float) -> list:
        """``(due_time, message)`` of every message due by ``now``, in due order."""
        out = []
        h = self._heap
        while h and h[0][0] <= now:
            t, _, m = heapq.heappop(h)
            out.append((t, m))
        self.n_out += len(out)
        return out

    def __len__(self) -> int:
        return len(self._heap)
