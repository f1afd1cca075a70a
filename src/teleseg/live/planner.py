"""Synthesis off the Edge's control loop: a worker thread computes
:class:`~teleseg.protocols.edge.PlanJob` and the Edge collects the result on a later tick.

Only the newest job waiting is computed (a job superseded before it started is skipped: the
Edge would discard its result). Each job's compute time (``time.perf_counter``) is kept in
``job.compute_s`` and in :attr:`ThreadPlanner.times` per kind of command.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

__all__ = ["ThreadPlanner"]

log = logging.getLogger("teleseg.edge")


class ThreadPlanner:
    def __init__(self, bank, limits):
        self.bank = bank
        self.limits = limits
        self._todo: deque = deque()
        self._done: deque = deque()
        self._wake = threading.Condition()
        self._stop = False
        self.times: dict[str, list[float]] = {}
        self.skipped = 0
        self.failed = 0
        self._thread = threading.Thread(target=self._run, name="planner", daemon=True)
        self._thread.start()

    def submit(self, job) -> None:
        with self._wake:
            self._todo.append(job)
            self._wake.notify()

    def collect(self) -> list:
        out = []
        while self._done:
            out.append(self._done.popleft())
        return out

    def close(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        from .priority import raise_thread

        raise_thread("helper")  # not the control loop's priority, which it may inherit
        while True:
            with self._wake:
                while not self._todo and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                job = self._todo.pop()
                self.skipped += len(self._todo)
                self._todo.clear()
            t0 = time.perf_counter()
            try:
                traj = job.compute(self.bank, self.limits)
            except Exception:
                self.failed += 1
                log.exception("synthesis of %s failed", job.msg.letter)
                traj = None
            job.compute_s = time.perf_counter() - t0
            self.times.setdefault(job.msg.kind, []).append(job.compute_s)
            self._done.append((job, traj))
