"""A discrete-event simulator on a virtual clock.

Events are ``(time, priority, insertion order)``-ordered callbacks: equal times run by
ascending ``priority`` (default 0), then in the order they were scheduled, so a run is fully
deterministic. Periodic tasks compute their k-th firing time as ``start + k * period`` (one
multiplication, no accumulated rounding drift).

The same component code runs under a virtual clock (``Simulator.run``: as fast as possible)
and a wall clock (``Simulator.run_realtime``: events are paced against
:class:`~teleseg.sim.clock.WallClock`, re-syncing instead of drifting when the callbacks fall
behind, as MuJoCo's viewer loop does). Components read time from a
:class:`~teleseg.sim.clock.Clock` (``sim.clock``) and schedule work through the simulator.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from typing import Any

from .clock import Clock, Pacer, VirtualClock

__all__ = ["Simulator", "Event", "PeriodicTask"]


class Event:
    """Handle of a scheduled callback; ``cancel()`` prevents it from running."""

    __slots__ = ("time", "priority", "seq", "callback", "args", "cancelled")

    def __init__(self, t: float, priority: int, seq: int, callback: Callable[..., Any],
                 args: tuple):
        self.time = t
        self.priority = priority
        self.seq = seq
        self.callback = callback
        self.args = args
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True

    def __repr__(self) -> str:
        name = getattr(self.callback, "__qualname__", repr(self.callback))
        return f"Event(t={self.time!r}, priority={self.priority}, seq={self.seq}, {name})"


class PeriodicTask:
    """Handle of a periodic callback (see :meth:`Simulator.every`).

    ``count`` is the number of firings so far; ``next_time`` the time of the next one (or None
    when finished or cancelled). ``cancel()`` stops it.
    """

    def __init__(self, sim: Simulator, period: float, callback: Callable[..., Any],
                 args: tuple, start: float, until: float | None, priority: int):
        self.sim = sim
        self.period = period
        self.start = start
        self.until = until
        self.callback = callback
        self.args = args
        self.priority = priority
        self.count = 0
        self._event: Event | None = None
        self._schedule_next()

    def time_of(self, k: int) -> float:
        """The k-th firing time, ``start + k * period``."""
        return self.start + k * self.period

    @property
    def next_time(self) -> float | None:
        return None if self._event is None else self._event.time

    def _schedule_next(self) -> None:
        t = self.time_of(self.count)
        if self.until is not None and t > self.until:
            self._event = None
            return
        self._event = self.sim.schedule(t, self._fire, priority=self.priority)

    def _fire(self) -> None:
        self.count += 1
        # schedule the next firing first, so a callback may cancel() its own task
        self._schedule_next()
        self.callback(*self.args)

    def cancel(self) -> None:
        if self._event is not None:
            self._event.cancel()
            self._event = None


class Simulator:
    """Discrete-event simulator.

    Parameters
    ----------
    start : float
        Initial virtual time in seconds (default 0).

    Attributes
    ----------
    now : float
        Current virtual time (s): the time of the event being run, or where ``run`` stopped.
    clock : VirtualClock
        A :class:`~teleseg.sim.clock.Clock` reading ``now``, for components.
    n_events : int
        Number of events run so far.
    resyncs : int
        Times :meth:`run_realtime` re-synced virtual to wall time after falling behind.
    """

    def __init__(self, start: float = 0.0):
        start = float(start)
        if not math.isfinite(start):
            raise ValueError(f"Simulator: start must be finite, got {start!r}")
        self._now = start
        self._queue: list[tuple[float, int, int, Event]] = []
        self._seq = 0
        self.n_events = 0
        self.resyncs = 0
        self.clock = VirtualClock(self)

    @property
    def now(self) -> float:
        return self._now

    @property
    def pending(self) -> int:
        """Number of queued events (cancelled ones included until they are popped)."""
        return len(self._queue)

    def peek(self) -> float | None:
        """Time of the next live event, or None if the queue is empty."""
        q = self._queue
        while q and q[0][3].cancelled:
            heapq.heappop(q)
        return q[0][0] if q else None

    def schedule(self, t: float, callback: Callable[..., Any], *args: Any,
                 priority: int = 0) -> Event:
        """Run ``callback(*args)`` at virtual time ``t`` (>= ``now``).

        Equal times run by ascending ``priority``, then in scheduling order.
        """
        t = float(t)
        if not t >= self._now:  # also rejects NaN
            raise ValueError(f"Simulator.schedule: t must be >= now ({self._now!r}), got {t!r}")
        if math.isinf(t):
            raise ValueError(f"Simulator.schedule: t must be finite, got {t!r}")
        seq = self._seq
        self._seq = seq + 1
        ev = Event(t, priority, seq, callback, args)
        heapq.heappush(self._queue, (t, priority, seq, ev))
        return ev

    def after(self, delay: float, callback: Callable[..., Any], *args: Any,
              priority: int = 0) -> Event:
        """Run ``callback(*args)`` ``delay`` seconds (>= 0) from now."""
        delay = float(delay)
        if not delay >= 0.0:
            raise ValueError(f"Simulator.after: delay must be >= 0 seconds, got {delay!r}")
        return self.schedule(self._now + delay, callback, *args, priority=priority)

    def every(self, period: float, callback: Callable[..., Any], *args: Any,
              start: float = 0.0, until: float | None = None,
              priority: int = 0) -> PeriodicTask:
        """Run ``callback(*args)`` at ``start + k * period`` for k = 0, 1, ... while <= ``until``.

        ``start`` must be >= ``now``. The firing times are computed by multiplication, so
        after any number of periods the k-th firing is exactly ``start + k * period``.
        """
        period = float(period)
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"Simulator.every: period must be > 0 seconds, got {period!r}")
        start = float(start)
        if not (math.isfinite(start) and start >= self._now):
            raise ValueError(f"Simulator.every: start must be finite and >= now "
                             f"({self._now!r}), got {start!r}")
        if until is not None:
            until = float(until)
            if math.isnan(until):
                raise ValueError("Simulator.every: until must not be NaN")
        return PeriodicTask(self, period, callback, args, start, until, priority)

    def step(self) -> bool:
        """Run the next live event; False if there was none."""
        q = self._queue
        while q:
            t, _, _, ev = heapq.heappop(q)
            if ev.cancelled:
                continue
            self._now = t
            self.n_events += 1
            ev.callback(*ev.args)
            return True
        return False

    def run(self, until: float | None = None) -> int:
        """Run events with time <= ``until`` (all, if None); return how many ran.

        Afterwards ``now`` is ``until`` (if given and not earlier than ``now``), else the time
        of the last event. Events scheduled by callbacks at or before ``until`` run too.
        """
        if until is not None:
            until = float(until)
            if math.isnan(until):
                raise ValueError("Simulator.run: until must not be NaN")
        q = self._queue
        pop = heapq.heappop
        n = 0
        while q:
            head = q[0]
            if until is not None and head[0] > until:
                break
            pop(q)
            ev = head[3]
            if ev.cancelled:
                continue
            self._now = head[0]
            n += 1
            ev.callback(*ev.args)
        self.n_events += n
        if until is not None and until > self._now:
            self._now = until
        return n

    def run_realtime(self, until: float, speed: float = 1.0, clock: Clock | None = None,
                     sleep: Callable[[float], Any] = time.sleep, max_lag: float = 0.05
                     ) -> int:
        """Run events up to ``until``, each no earlier than its virtual time on a wall clock.

        Virtual time ``t`` maps to wall time ``origin + (t - t0) / speed``. If the callbacks
        fall more than ``max_lag`` seconds (wall) behind, the mapping is re-synced to the
        present instead of racing to catch up (``self.resyncs`` counts these). ``clock`` and
        ``sleep`` are injectable for tests (default: :class:`WallClock`, ``time.sleep``). The
        pacing is :class:`~teleseg.sim.clock.Pacer`'s, the one the live nodes use.
        """
        if not speed > 0.0:
            raise ValueError(f"Simulator.run_realtime: speed must be > 0, got {speed!r}")
        pacer = Pacer(clock, sleep, speed=speed, max_lag=max_lag)
        pacer.start(self._now)
        n = 0
        try:
            while True:
                t_next = self.peek()
                if t_next is None or t_next > until:
                    break
                pacer.wait(t_next)
                self.step()
                n += 1
            wait = -pacer.lag(until)
            if wait > 0.0:
                sleep(wait)
        finally:
            self.resyncs += pacer.resyncs
        if until > self._now:
            self._now = until
        return n
