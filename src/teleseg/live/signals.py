"""How a live process ends on a signal: the nodes stop their loops, the benchmarks unwind."""
from __future__ import annotations

import signal
import threading


def stop_on_signals() -> threading.Event:
    """An event that SIGTERM and SIGINT set (a node's loops watch it and end cleanly)."""
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return stop


def sigterm_as_interrupt() -> None:
    """SIGTERM ends the run as Ctrl-C does: every process it started is stopped."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)
