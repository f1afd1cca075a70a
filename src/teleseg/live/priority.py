"""Scheduling priority of the live nodes' latency-critical threads (Linux; elsewhere nothing).

:func:`raise_thread` gives the *calling* thread a real-time policy, ``SCHED_FIFO`` at the
role's priority (:data:`FIFO`), where the process may (root, or ``CAP_SYS_NICE``, or an
``RLIMIT_RTPRIO`` that allows it); where it may not, a lower nice value (:data:`NICE`) if
that is allowed; else it leaves the thread as it is. It never raises: what the thread got is
returned (and logged once per role and outcome), so a node runs the same everywhere, only
with more or less jitter.

Which threads: the Edge's control loop (``control``: it must start every 4 ms period on
time, whatever else the machine runs; it sleeps most of each period); Zenoh's threads, the
subscriber callbacks and the Remote's sample thread (``io``: each message's way, part of the
hop delay); every other Python thread of an Edge (``helper``, the lowest real-time priority:
the planner, the reporter, the clock probers). The helpers are raised as well because the
threads of a process share one lock, the GIL: a helper at the normal policy that holds it
when other real-time work takes the cores keeps the control loop waiting (a priority
inversion: stalls of 10-40 ms at letters' ends were seen so). A loop that cannot keep up
anyway (most of a second's deadlines missed, or a Remote a quarter of a second behind its
operator) goes back to the normal policy (:func:`normal_thread`), so that an overloaded
machine (50 sessions on two cores) is not starved by it. A real-time thread that spun would
hold a core; Linux keeps 5 % of every second for the others
(``/proc/sys/kernel/sched_rt_runtime_us``).

``TELESEG_PRIORITY`` chooses: ``fifo`` (the default: a real-time policy where permitted,
else nice), ``nice`` (never a real-time policy), ``off`` (leave every thread as it is).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading

__all__ = ["FIFO", "NICE", "Overload", "mode", "normal_thread", "raise_thread", "raised"]

FIFO = {"control": 20, "io": 10, "helper": 1}
"""SCHED_FIFO priority per role (1-99; above every normal thread, below the kernel's own
real-time threads, which run at 50 and 99)."""
NICE = {"control": -10, "io": -5, "helper": None}
"""The nice value per role where a real-time policy is not permitted (None: the process's)."""
log = logging.getLogger("teleseg.priority")
_BASE_NICE = os.getpriority(os.PRIO_PROCESS, os.getpid()) if hasattr(os, "getpriority") else 0
"""The process's nice value when this module was imported (its main thread's)."""
_logged: set = set()
_lock = threading.Lock()


def mode() -> str:
    m = os.environ.get("TELESEG_PRIORITY", "fifo").strip().lower() or "fifo"
    return m if m in ("fifo", "nice", "off") else "fifo"


def raise_thread(role: str) -> str:
    """Set the calling thread's scheduling priority for ``role`` (``control``, ``io`` or
    ``helper``); returns what it got: ``"fifo N"``, ``"nice N"`` or ``"unchanged (why)"``."""
    if role not in FIFO:
        raise ValueError(f"priority role must be one of {sorted(FIFO)}, got {role!r}")
    got = _raise(role, mode())
    with _lock:
        if (role, got) not in _logged:
            _logged.add((role, got))
            log.info("%s thread priority: %s", role, got)
    return got


def _raise(role: str, m: str) -> str:
    if m == "off":
        return "unchanged (TELESEG_PRIORITY=off)"
    tid = threading.get_native_id()
    if m == "fifo" and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(FIFO[role]))
            return f"fifo {FIFO[role]}"
        except OSError:  # not permitted (or no real-time budget): try nice
            pass
    if not hasattr(os, "setpriority"):
        return "unchanged (no thread priorities on this system)"
    nice = _BASE_NICE if NICE[role] is None else NICE[role]
    try:
        normal_thread()  # (a thread started by a raised one inherited its policy)
        if os.getpriority(os.PRIO_PROCESS, tid) > nice:
            os.setpriority(os.PRIO_PROCESS, tid, nice)  # Linux: this thread's
        return f"nice {os.getpriority(os.PRIO_PROCESS, tid)}"
    except OSError as exc:
        return f"unchanged ({exc.strerror or exc})"


def normal_thread() -> None:
    """The calling thread back to the normal policy and the process's nice value (a thread
    that a raised one started inherits its policy: the planner, the reporter)."""
    tid = threading.get_native_id()
    try:
        if hasattr(os, "sched_getscheduler") and \
                os.sched_getscheduler(tid) not in (os.SCHED_OTHER, getattr(os, "SCHED_BATCH", -1)):
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        if hasattr(os, "setpriority") and os.getpriority(os.PRIO_PROCESS, tid) < _BASE_NICE:
            os.setpriority(os.PRIO_PROCESS, tid, _BASE_NICE)
    except OSError as exc:  # lowering is always permitted; say so if it was not
        log.warning("could not lower a thread's priority: %s", exc)


@contextlib.contextmanager
def raised(role: str):
    """The calling thread at ``role``'s priority inside the block (``as`` what it got), as it
    was afterwards: the
    threads it starts inside inherit the raised priority (Zenoh's runtime threads, started
    when a node opens its session: :class:`teleseg.net.zenoh_transport.Node`)."""
    tid = threading.get_native_id()
    try:
        policy = os.sched_getscheduler(tid) if hasattr(os, "sched_getscheduler") else None
        param = os.sched_getparam(tid) if policy is not None else None
        nice = os.getpriority(os.PRIO_PROCESS, tid) if hasattr(os, "getpriority") else None
    except OSError:
        policy = param = nice = None
    got = raise_thread(role)
    try:
        yield got
    finally:
        try:
            if policy is not None:
                os.sched_setscheduler(tid, policy, param)
            if nice is not None and os.getpriority(os.PRIO_PROCESS, tid) != nice:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
        except OSError as exc:
            log.warning("could not restore a thread's priority: %s", exc)


class Overload:
    """Whether a periodic loop cannot keep up: :meth:`update` with the schedule time ``s`` of
    each tick (seconds) and the deadlines missed so far returns True once, at the end of the
    first whole second (schedule time, from ``s0``) in which more than ``fraction`` of the
    ``rate`` deadlines were missed."""

    def __init__(self, s0: float, rate: float, fraction: float = 0.5):
        self.rate, self.fraction = float(rate), float(fraction)
        self._start, self._missed0 = float(s0), 0
        self.fired = False
        self.last = 0  # deadlines missed in the last whole second

    def update(self, s: float, missed: int) -> bool:
        if s - self._start < 1.0:
            return False
        self.last = missed - self._missed0
        self._start, self._missed0 = s, missed
        if self.fired or self.last <= self.fraction * self.rate:
            return False
        self.fired = True
        return True
