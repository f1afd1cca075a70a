"""Scheduling priority of the live nodes' latency-critical threads (Linux; elsewhere nothing).

:func:`raise_thread` gives the *calling* thread a real-time policy, ``SCHED_FIFO`` at the
role's priority (:data:`FIFO`), where the process may (root, or ``CAP_SYS_NICE``, or an
``RLIMIT_RTPRIO`` that allows it); where it may not, a lower nice value (:data:`NICE`) if
that is allowed; else it leaves the thread as it is. It never raises: what the thread got is
returned (and logged once per role and outcome), so a node runs the same everywhere, only
with more or less jitter.

Which threads: the Edge's control loop (``control``: it must start every 4 ms period on
time, whatever else the machine runs; a thread that sleeps most of each period, so a real-time
policy costs the other work almost nothing); the Zenoh callbacks that receive commands and
states (``io``: the receipt is part of the hop delay). Not the planner, the reporter or the
clock probers: long computations at a real-time priority would starve the rest of the
machine. A real-time thread that spun would hold a core; Linux keeps 5 % of every second for
the others (``/proc/sys/kernel/sched_rt_runtime_us``) and the loops here sleep each period.

``TELESEG_PRIORITY`` chooses: ``fifo`` (the default: a real-time policy where permitted,
else nice), ``nice`` (never a real-time policy), ``off`` (leave every thread as it is).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading

__all__ = ["FIFO", "NICE", "mode", "normal_thread", "raise_thread", "raised"]

FIFO = {"control": 20, "io": 10}
"""SCHED_FIFO priority per role (1-99; above every normal thread, below the kernel's own
real-time threads, which run at 50 and 99)."""
NICE = {"control": -10, "io": -5}
"""The nice value per role where a real-time policy is not permitted."""
log = logging.getLogger("teleseg.priority")
_BASE_NICE = os.getpriority(os.PRIO_PROCESS, os.getpid()) if hasattr(os, "getpriority") else 0
"""The process's nice value when this module was imported (its main thread's)."""
_logged: set = set()
_lock = threading.Lock()


def mode() -> str:
    m = os.environ.get("TELESEG_PRIORITY", "fifo").strip().lower() or "fifo"
    return m if m in ("fifo", "nice", "off") else "fifo"


def raise_thread(role: str) -> str:
    """Raise the calling thread's scheduling priority for ``role`` (``control`` or ``io``);
    returns what it got: ``"fifo N"``, ``"nice N"`` or ``"unchanged (why)"``."""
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
    try:
        if os.getpriority(os.PRIO_PROCESS, tid) > NICE[role]:  # never lower it
            os.setpriority(os.PRIO_PROCESS, tid, NICE[role])  # Linux: this thread's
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
    """The calling thread at ``role``'s priority inside the block, as it was afterwards: the
    threads it starts inside inherit the raised priority (Zenoh's runtime threads, started
    when a node opens its session: :class:`teleseg.net.zenoh_transport.Node`)."""
    tid = threading.get_native_id()
    try:
        policy = os.sched_getscheduler(tid) if hasattr(os, "sched_getscheduler") else None
        param = os.sched_getparam(tid) if policy is not None else None
        nice = os.getpriority(os.PRIO_PROCESS, tid) if hasattr(os, "getpriority") else None
    except OSError:
        policy = param = nice = None
    raise_thread(role)
    try:
        yield
    finally:
        try:
            if policy is not None:
                os.sched_setscheduler(tid, policy, param)
            if nice is not None and os.getpriority(os.PRIO_PROCESS, tid) != nice:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
        except OSError as exc:
            log.warning("could not restore a thread's priority: %s", exc)
