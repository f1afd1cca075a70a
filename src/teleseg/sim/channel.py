"""A :class:`Channel` puts a :class:`~teleseg.net.links.Link` on a simulator's timeline."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..net.links import Link
from .core import Simulator

__all__ = ["Channel"]


class Channel:
    """Deliver messages sent over ``link`` to ``receiver(message)`` at their arrival times.

    ``send(message)`` hands the message to the link at ``sim.now`` and schedules one
    ``receiver(message)`` call per arrival (none if lost, two if duplicated). The receiver reads
    the arrival time from the simulator (``sim.now``); messages carry their own time stamps if
    the receiver needs the send time (e.g. to drop stale commands).

    Parameters
    ----------
    sim : Simulator
    link : Link
    receiver : callable or None
        ``receiver(message)``; may be set later with :meth:`connect`.
    priority : int
        Priority of the delivery events (ties with other events at the same time).

    Attributes
    ----------
    n_sent, n_delivered : int
        Messages handed to the link, and deliveries run so far.
    """

    def __init__(self, sim: Simulator, link: Link,
                 receiver: Callable[[Any], Any] | None = None, priority: int = 0):
        self.sim = sim
        self.link = link
        self.receiver = receiver
        self.priority = priority
        self.n_sent = 0
        self.n_delivered = 0

    def connect(self, receiver: Callable[[Any], Any]) -> None:
        self.receiver = receiver

    def send(self, message: Any) -> int:
        """Send ``message`` now; return the number of scheduled deliveries."""
        if self.receiver is None:
            raise RuntimeError("Channel.send: no receiver connected")
        self.n_sent += 1
        arrivals = self.link.send(self.sim.now, message)
        for t, msg in arrivals:
            self.sim.schedule(t, self._deliver, msg, priority=self.priority)
        return len(arrivals)

    def _deliver(self, message: Any) -> None:
        self.n_delivered += 1
        self.receiver(message)  # type: ignore[misc]
