"""Keep a plant's simulated time in step with a clock, the way MuJoCo's viewer does it
(``mujoco/viewer.py::_physics_loop``): step the plant at its fixed period while simulated time
lags the clock since the last synchronisation, and re-synchronise (drop the backlog, count it)
when the two drift apart by more than ``max_lag``, instead of ``sleep(dt)`` pacing that drifts.

The clock is a parameter: ``time.perf_counter`` live, any callable returning seconds under a
virtual clock (benchmarks, tests), so the same loop runs both ways (STYLE 6, 8). The pacing is
:class:`~teleseg.sim.clock.Pacer`'s (plant time is its schedule time), the one pacer of the
simulator's real-time mode and of the live nodes.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from ..sim.clock import Pacer
from .base import PlantState, Setpoint

__all__ = ["RealtimeLoop"]


class RealtimeLoop:
    """Advance ``plant`` to the clock.

    Parameters
    ----------
    plant
        Anything with ``dt``, ``time`` and ``step(setpoint)``.
    clock : callable, optional
        Seconds, monotonic; default ``time.perf_counter``.
    max_lag : float
        Largest backlog (s) worked off by stepping; beyond it the loop re-synchronises.
    max_steps : int
        Most plant steps per :meth:`advance` call (the viewer's refresh-time bound), so that a
        slow plant cannot starve the caller.

    Attributes
    ----------
    n_resyncs : int
        Times the loop dropped a backlog (misaligned clocks, or a stall longer than
        ``max_lag``).
    """

    def __init__(self, plant, clock: Callable[[], float] | None = None, max_lag: float = 0.1,
                 max_steps: int = 1000) -> None:
        if not max_lag > 0:
            raise ValueError(f"max_lag must be positive, got {max_lag}")
        self.plant = plant
        self.clock = time.perf_counter if clock is None else clock
        self.max_lag = float(max_lag)
        self.max_steps = int(max_steps)
        self._pacer = Pacer(_CallableClock(self.clock))
        self._synced = False

    @property
    def n_resyncs(self) -> int:
        return self._pacer.resyncs

    def resync(self) -> None:
        self._pacer.start(self.plant.time)
        self._synced = True

    def advance(self, setpoint: Callable[[float], Setpoint | None]) -> list[PlantState]:
        """Step the plant until its time catches up with the clock.

        ``setpoint(t)`` gives the setpoint for the tick starting at plant time ``t`` (None when
        no fresh command is available: the plant brakes and holds).
        """
        if not self._synced:
            self.resync()
            return []
        pacer = self._pacer
        lag = pacer.lag(self.plant.time)
        if lag > self.max_lag or lag < -self.max_lag:
            self.resync()
            pacer.resyncs += 1
            return []
        out = []
        dt = self.plant.dt
        while pacer.lag(self.plant.time + dt) >= -1e-12 and len(out) < self.max_steps:
            out.append(self.plant.step(setpoint(self.plant.time)))
        return out


class _CallableClock:
    __slots__ = ("now",)

    def __init__(self, fn: Callable[[], float]):
        self.now = fn
