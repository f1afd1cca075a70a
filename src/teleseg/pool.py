"""The worker processes of the calibration and the benchmarks: one kept pool, forked by a
``forkserver`` that imported teleseg once (:mod:`teleseg.warm`). No numerical code here, so
that a command starts the server before it imports any (``teleseg train``: the server's
imports, about 1.8 s of CPU, run while the command loads its data and trains)."""

from __future__ import annotations

PRELOAD = ["teleseg.warm"]
"""Modules the forkserver imports once, before it forks any worker (see :func:`mp_context`,
:func:`preload`)."""


def preload(module: str) -> None:
    """Have the forkserver also import ``module`` before it forks any worker; before the server
    starts (the first worker, or :func:`start_forkserver`), else it has no effect."""
    if module not in PRELOAD:
        PRELOAD.append(module)


_PROCESS_POOL = []


def mp_context():
    """The ``forkserver`` start method, its server preloaded with :data:`PRELOAD`: every worker
    it forks starts with teleseg imported and the compiled kernels loaded (about 2 s of CPU
    each otherwise). Not ``fork``: a process that already ran an OpenMP pool (scikit-learn's
    k-means in ``train_bank``) deadlocks its forked children in their first k-means; the
    forkserver is a fresh process that trains nothing."""
    import multiprocessing

    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))  # no effect once the server runs
    return ctx


def start_forkserver() -> None:
    """Start the forkserver of :func:`mp_context` now, without a worker: it imports
    :data:`PRELOAD` (about 1.8 s of CPU) while this process goes on (loading data, say), and
    the first worker forks sooner. (The first worker's start otherwise waits for those
    imports in the thread that asks for it.)"""
    from multiprocessing import forkserver

    mp_context()
    forkserver.ensure_running()


def process_pool(jobs: int = 2):
    """A pool of ``jobs`` worker processes (:func:`mp_context`) kept for this process's next
    calibrations (:mod:`teleseg.recognition.calibrate`): the recognition benchmark calibrates
    six splits, and a worker's start costs more than a fold's training."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    key = (jobs, os.getpid())
    if not _PROCESS_POOL or _PROCESS_POOL[0][0] != key:
        if not _PROCESS_POOL:
            import atexit

            atexit.register(_close_process_pool)
        _close_process_pool()
        _PROCESS_POOL[:] = [(key, ProcessPoolExecutor(jobs, mp_context=mp_context()))]
    return _PROCESS_POOL[0][1]


def _close_process_pool() -> None:
    import os

    if _PROCESS_POOL and _PROCESS_POOL[0][0][1] == os.getpid():
        _PROCESS_POOL[0][1].shutdown(wait=True)
    _PROCESS_POOL.clear()
