"""Clocks: the one thing components may ask about time.

A component takes a :class:`Clock` and calls ``clock.now()`` (seconds). Under simulation that
is a :class:`VirtualClock` reading the simulator's virtual time; live, a :class:`WallClock`
(``time.monotonic``, never jumps with the system time). Components never call ``time.*``
themselves, so the same code runs in benchmarks and on the robot.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from .core import Simulator

__all__ = ["Clock", "VirtualClock", "WallClock", "ManualClock", "OffsetClock", "Pacer"]


@runtime_checkable
class Clock(Protocol):
    """Anything with ``now() -> float`` (seconds, monotonic non-decreasing)."""

    def now(self) -> float: ...


class VirtualClock:
    """The virtual time of a :class:`~teleseg.sim.core.Simulator`."""

    __slots__ = ("sim",)

    def __init__(self, sim: Simulator):
        self.sim = sim

    def now(self) -> float:
        return self.sim.now


class WallClock:
    """Monotonic wall time in seconds since ``origin`` (default: the clock's creation)."""

    __slots__ = ("origin",)

    def __init__(self, origin: float | None = None):
        self.origin = time.monotonic() if origin is None else float(origin)

    def now(self) -> float:
        return time.monotonic() - self.origin


class ManualClock:
    """A clock set by hand (tests): ``advance(dt)`` or ``set(t)``; also a fake ``sleep``."""

    def __init__(self, t: float = 0.0):
        self.t = float(t)

    def now(self) -> float:
        return self.t

    def set(self, t: float) -> None:
        if t < self.t:
            raise ValueError(f"ManualClock.set: t must not go backwards ({t!r} < {self.t!r})")
        self.t = float(t)

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"ManualClock.advance: dt must be >= 0, got {dt!r}")
        self.t += float(dt)

    sleep = advance


class OffsetClock:
    """Another clock shifted by a constant ``offset`` (s): a node whose clock is skewed (tests
    inject +-5 s), or a clock read in another node's time base."""

    __slots__ = ("base", "offset")

    def __init__(self, base: Clock, offset: float = 0.0):
        self.base = base
        self.offset = float(offset)

    def now(self) -> float:
        return self.base.now() + self.offset


class Pacer:
    """The one real-time pacer: schedule time ``s`` is due at wall time
    ``origin + (s - s0) / speed`` on ``clock``.

    Deadlines are computed from the origin (``start + k * period`` for a periodic loop), never
    from when a sleep returned, so a loop paced by it does not drift. Work that starts late is
    accounted for: :meth:`wait` returns the lateness, counts a *missed* deadline when the work
    starts more than ``tolerance`` after its deadline, and when it falls more than ``max_lag``
    behind re-synchronises (moves the origin to the present instead of racing to catch up;
    ``resyncs`` counts these), the way MuJoCo's viewer re-syncs simulated and wall time.

    ``worst_lateness`` is the largest lateness seen (wall s), skipped ticks included.

    Users: :meth:`teleseg.sim.core.Simulator.run_realtime` (events at their virtual times),
    :class:`teleseg.plants.loop.RealtimeLoop` (a plant stepped to the clock, polled with
    :meth:`lag`) and the live nodes' loops (:meth:`ticks`).

    Parameters
    ----------
    clock : Clock, optional
        Default a :class:`WallClock`.
    sleep : callable, optional
        ``sleep(seconds)``; default ``time.sleep`` (tests pass ``ManualClock.sleep``).
    speed : float
        Schedule seconds per wall second.
    max_lag : float
        Lateness (wall s) beyond which the pacer re-synchronises (inf: never).
    tolerance : float
        Lateness (wall s) beyond which a deadline counts as missed (inf: never counted).
    """

    def __init__(self, clock: Clock | None = None, sleep: Callable[[float], Any] = time.sleep,
                 speed: float = 1.0, max_lag: float = math.inf, tolerance: float = math.inf):
        if not speed > 0.0:
            raise ValueError(f"Pacer: speed must be > 0, got {speed!r}")
        if not max_lag > 0.0:
            raise ValueError(f"Pacer: max_lag must be > 0, got {max_lag!r}")
        self.clock = WallClock() if clock is None else clock
        self.sleep = sleep
        self.speed = float(speed)
        self.max_lag = float(max_lag)
        self.tolerance = float(tolerance)
        self.origin: float | None = None
        self.s0 = 0.0
        self.resyncs = 0
        self.missed = 0
        self.n_waits = 0
        self.worst_lateness = 0.0

    def start(self, s0: float = 0.0, origin: float | None = None) -> None:
        """Schedule time ``s0`` is due at ``origin`` (default: now)."""
        self.s0 = float(s0)
        self.origin = self.clock.now() if origin is None else float(origin)

    resync = start

    def due(self, s: float) -> float:
        """Wall time at which schedule time ``s`` is due."""
        if self.origin is None:
            raise RuntimeError("Pacer.due: call start() first")
        return self.origin + (s - self.s0) / self.speed

    def lag(self, s: float) -> float:
        """How late (wall s, negative: early) it is for schedule time ``s`` now."""
        return self.clock.now() - self.due(s)

    def wait(self, s: float) -> float:
        """Sleep until schedule time ``s`` is due; returns the lateness (0 if on time).

        A lateness above ``max_lag`` re-synchronises (``s`` is due now); above ``tolerance`` the
        deadline counts as missed."""
        lag = self.lag(s)
        self.n_waits += 1
        if lag < 0.0:
            self.sleep(-lag)
            return 0.0
        if lag > self.tolerance:
            self.missed += 1
        self.worst_lateness = max(self.worst_lateness, lag)
        if lag > self.max_lag:
            self.origin += lag
            self.resyncs += 1
        return lag

    def ticks(self, period: float, stop: Callable[[], bool] = lambda: False, k0: int = 0):
        """Yield ``(k, s_k)`` for ``s_k = s0 + k * period`` once each is due, until ``stop()``.

        A tick whose deadline passed more than a whole period ago is skipped (counted in
        ``missed``: its slot was taken), so a stalled loop resumes on the grid without a burst;
        ``resyncs`` counts stalls beyond ``max_lag``. Call :meth:`start` first (default: now).
        """
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"Pacer.ticks: period must be > 0 seconds, got {period!r}")
        if self.origin is None:
            self.start()
        k = k0
        while not stop():
            s = self.s0 + k * period
            lag = self.lag(s)
            if lag >= period:  # this tick's slot is gone: skip to the current one
                self.worst_lateness = max(self.worst_lateness, lag)
                skipped = int(lag // period)
                self.missed += skipped
                k += skipped
                s = self.s0 + k * period
            self.wait(s)
            if stop():
                return
            yield k, s
            k += 1
