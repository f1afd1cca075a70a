"""The Edge's estimate of the session's clock (the Remote's), NTP-style over Zenoh.

A probe is one query on ``teleseg/<s>/clock``: the Edge notes its clock ``t1`` before and ``t4``
after, the Remote answers with its clock ``t_r``. Assuming the query and the reply take equally
long, ``offset = t_r - (t1 + t4) / 2`` (Remote minus Edge) and the assumption costs at most half
the round trip ``t4 - t1``. Of the last ``window`` probes the one with the shortest round trip
wins (the minimum-round-trip filter: a probe delayed on either leg by a busy machine or router
gets a long round trip and is ignored); ``error`` is half its round trip, a bound on how wrong
the estimate can be if the two legs differ (plus the drift of the clocks since, negligible
over a session).

Why not Zenoh's timestamps: they come from each session's hybrid logical clock, which is built
on the host's system time and assumes hosts already synchronised (it refuses stamps too far in
the future rather than estimating an offset). teleseg's nodes stamp with their own monotonic
clocks, which differ by an unknown offset, and a test skews one of them by +-5 s: the offset has
to be measured, and its error known.
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["OffsetEstimator", "SessionClock"]


class OffsetEstimator:
    """Minimum-round-trip offset filter over the last ``window`` probes."""

    def __init__(self, window: int = 32):
        self.window = int(window)
        self._probes: deque = deque(maxlen=self.window)
        self._min = None
        self.n_probes = 0

    def add(self, t1: float, t_remote: float, t4: float) -> None:
        """One probe: sent at local ``t1``, answered with ``t_remote``, back at local ``t4``."""
        rtt = t4 - t1
        if not (math.isfinite(rtt) and rtt >= 0 and math.isfinite(t_remote)):
            raise ValueError(f"a clock probe needs t1 <= t4 and finite times, got {t1!r}, "
                             f"{t_remote!r}, {t4!r}")
        self._probes.append((rtt, t_remote - 0.5 * (t1 + t4)))
        self._min = min(self._probes)  # read every control tick: kept, not searched for
        self.n_probes += 1

    @property
    def ready(self) -> bool:
        return bool(self._probes)

    def _best(self):
        if self._min is None:
            raise RuntimeError("no clock probe yet")
        return self._min

    @property
    def offset(self) -> float:
        """Remote clock minus local clock (s)."""
        return self._best()[1]

    @property
    def error(self) -> float:
        """Bound on the error of :attr:`offset` (s): half the chosen probe's round trip."""
        return 0.5 * self._best()[0]

    @property
    def rtt(self) -> float:
        return self._best()[0]


class SessionClock:
    """A local clock read in the session's time base through an :class:`OffsetEstimator`.

    ``at(t_local)`` maps a local time; ``now()`` reads the local clock. Both never go backwards
    (a better probe may move the offset by a fraction of a millisecond)."""

    def __init__(self, local, estimator: OffsetEstimator):
        self.local = local
        self.estimator = estimator
        self._last = -math.inf

    def at(self, t_local: float) -> float:
        t = t_local + self.estimator.offset
        if t < self._last:
            return self._last
        self._last = t
        return t

    def now(self) -> float:
        return self.at(self.local.now())
