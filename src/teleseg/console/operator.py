"""The browser as the Remote's operator: strokes whose samples come as they are drawn.

The page sends the pen's points in the bank's frame (cm) with the browser's own time stamps
(seconds since the pen went down: ``PointerEvent.timeStamp`` of every coalesced event). A
:class:`BrowserStroke` resamples them to the bank's rate as they come: sample ``k`` is the
stroke's position at ``k * dt`` (linear interpolation between the two points around it), its
velocity the central difference of its neighbours (one-sided at the ends, as ``np.gradient``
on a replayed demonstration), so it is yielded once the point after ``(k + 1) * dt`` came; the
last one at the pen-up. While the pen is down and still the page repeats its position (a mouse
at rest fires no events), so the stroke's time never stalls.

:class:`BrowserOperator` is the :class:`~teleseg.live.remote.Operator` of the console: one
stroke per pen-down, handed to the Remote at once (the robot homes to its start while the
operator draws on).
"""

from __future__ import annotations

import math
import queue
import threading

import numpy as np

from ..live.remote import Operator

__all__ = ["MIN_SAMPLES", "BrowserOperator", "BrowserStroke", "OperatorGone", "StrokeRefused",
           "bank_frame"]

MIN_SAMPLES = 10
"""Fewest resampled samples of a stroke the Remote draws (a click is not a letter)."""


PEN_SILENT_S = 2.0
"""A page that sends nothing this long while its pen is down has gone (it repeats the pen's
position every 50 ms while it is at rest)."""


class OperatorGone(RuntimeError):
    """The page went away (tab closed, connection lost) in the middle of a stroke: nothing more
    is sent for it, so the Edge's deadman brakes the robot."""


class StrokeRefused(ValueError):
    """A stroke that cannot be a letter (too short, points that are not finite numbers)."""


def bank_frame(bank, margin: float = 0.15, workspace: float = 11.5) -> tuple[float, ...]:
    """``(x_min, y_min, x_max, y_max)`` in cm: the box the bank's letters are drawn in (the
    state means of every letter, widened by ``margin`` of its size on each side), inside the
    robot's workspace ``[-workspace, workspace]^2``."""
    means = np.asarray(bank.gmm.means)[..., : bank.n_dims].reshape(-1, bank.n_dims)
    lo, hi = means.min(0), means.max(0)
    pad = margin * (hi - lo)
    lo, hi = np.maximum(lo - pad, -workspace), np.minimum(hi + pad, workspace)
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


class BrowserStroke:
    """One stroke drawn on the page.

    ``start``: the pen-down point (cm), ``dt``: the bank's sample period, ``frame``: the box
    points are clamped to, ``label``: the letter the operator says they draw (optional).
    ``feed(points)`` with ``(t, x, y)`` rows (t in seconds since the pen-down), ``pen_up(t, x,
    y)``, ``abandon()`` (the page went away), ``refuse(reason)``: from the page's thread;
    :meth:`samples` from the Remote's."""

    def __init__(self, start, dt: float, frame=None, label: str | None = None,
                 t_down: float | None = None):
        self.dt = float(dt)
        self.label = label
        self.frame = frame
        self.t_down = t_down  # the pen-down on the Remote's clock (when the page said so)
        self._start = self._clamp(np.asarray(start, float))
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._t = [0.0]
        self._p = [self._start]
        self._grid: list[np.ndarray] = []
        self.ended = threading.Event()
        self.n_points = 1

    def _clamp(self, p: np.ndarray) -> np.ndarray:
        if not np.all(np.isfinite(p)):
            raise StrokeRefused(f"a point that is not a finite number: {p.tolist()}")
        if self.frame is None:
            return p
        x0, y0, x1, y1 = self.frame
        return np.clip(p, (x0, y0), (x1, y1))

    @property
    def start(self) -> np.ndarray:
        return self._start

    @property
    def positions(self) -> np.ndarray:
        """(T, 2) the resampled stroke (complete once the pen is up)."""
        return np.array(self._grid).reshape(-1, len(self._start))

    # ------------------------------------------------------------- the page's thread
    def feed(self, points) -> None:
        self._q.put(("pts", points))

    def pen_up(self, t: float, x: float, y: float) -> None:
        self._q.put(("up", (t, x, y)))

    def abandon(self) -> None:
        self._q.put(("gone", None))

    # ------------------------------------------------------------- the Remote's thread
    def _add(self, t, x, y) -> None:
        t = float(t)
        p = self._clamp(np.array([x, y], float))
        if not math.isfinite(t):
            raise StrokeRefused(f"a time stamp that is not a finite number: {t!r}")
        if t <= self._t[-1]:  # same time stamp (or out of order): the newest position wins
            if t == self._t[-1] and len(self._t) > 1:
                self._p[-1] = p
            return
        self._t.append(t)
        self._p.append(p)
        self.n_points += 1

    def _at(self, s: float) -> np.ndarray:
        t = np.asarray(self._t)
        p = np.asarray(self._p)
        return np.array([np.interp(s, t, p[:, j]) for j in range(p.shape[1])])

    def samples(self):
        """``(t, position, velocity)`` at the bank's rate, each as soon as it is known; the
        last at the pen-up. Raises :class:`OperatorGone` when the page went away,
        :class:`StrokeRefused` for a stroke shorter than :data:`MIN_SAMPLES` samples."""
        dt = self.dt
        k = 0  # next grid sample to yield
        up = None
        while True:
            try:
                what, data = self._q.get(timeout=PEN_SILENT_S)
            except queue.Empty:
                raise OperatorGone(f"no point from the page for {PEN_SILENT_S:g} s while the "
                                   f"pen was down") from None
            if what == "gone":
                raise OperatorGone("the page went away in the middle of the stroke")
            if what == "pts":
                for row in data:
                    self._add(*row[:3])
            else:
                self._add(*data)
                up = self._t[-1]
            # grid samples known now: position at k needs t >= k dt, velocity at k needs k+1
            last = up if up is not None else self._t[-1]
            n_known = int(math.floor(last / dt + 1e-9)) + 1
            if up is not None:
                n_known = int(round(up / dt)) + 1
            while len(self._grid) < n_known:
                self._grid.append(self._at(len(self._grid) * dt))
            final = up is not None
            if final and len(self._grid) < MIN_SAMPLES:
                self.ended.set()
                raise StrokeRefused(f"a stroke of {len(self._grid)} samples "
                                    f"({up:.2f} s): too short for a letter")
            ready = len(self._grid) if final else len(self._grid) - 1
            if not final and len(self._grid) < MIN_SAMPLES:
                continue  # the first samples wait until the stroke is surely a letter
            while k < ready:
                yield k * dt, self._grid[k], self._velocity(k, final)
                k += 1
            if final:
                self.ended.set()
                return

    def _velocity(self, k: int, final: bool) -> np.ndarray:
        g, dt = self._grid, self.dt
        if len(g) == 1:
            return np.zeros_like(g[0])
        if k == 0:
            return (g[1] - g[0]) / dt
        if k == len(g) - 1 and final:
            return (g[k] - g[k - 1]) / dt
        return (g[k + 1] - g[k - 1]) / (2 * dt)


class BrowserOperator(Operator):
    """Strokes from the page, one per pen-down (:meth:`begin` from the page's thread)."""

    def __init__(self, dt: float, frame=None):
        self.dt = float(dt)
        self.frame = frame
        self._strokes: queue.SimpleQueue = queue.SimpleQueue()

    def begin(self, x: float, y: float, label: str | None = None,
              t_down: float | None = None) -> BrowserStroke:
        st = BrowserStroke((x, y), self.dt, self.frame, label, t_down)
        self._strokes.put(st)
        return st

    def next_stroke(self, stop: threading.Event, poll: float = 0.1) -> BrowserStroke | None:
        """The next stroke (None once ``stop`` is set)."""
        while not stop.is_set():
            try:
                return self._strokes.get(timeout=poll)
            except queue.Empty:
                continue
        return None

    def strokes(self):
        stop = threading.Event()
        while True:
            st = self.next_stroke(stop)
            if st is None:
                return
            yield st
