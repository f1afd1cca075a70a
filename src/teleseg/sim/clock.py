"""Clocks: the one thing components may ask about time.

A component takes a :class:`Clock` and calls ``clock.now()`` (seconds). Under simulation that
is a :class:`VirtualClock` reading the simulator's virtual time; live, a :class:`WallClock`
(``time.monotonic``, never jumps with the system time). Components never call ``time.*``
themselves, so the same code runs in benchmarks and on the robot.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    from .core import Simulator

__all__ = ["Clock", "VirtualClock", "WallClock", "ManualClock"]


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
