"""What every worker of the recognition benchmark reads: one :class:`Context`, handed to each
worker process by the pool's initializer (:func:`init_worker`), or set in-process for
``--jobs 1``. Nothing is inherited from the parent by forking, so any start method works."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Context:
    bank: object  # teleseg.cloud.bank.Bank
    calibrations: dict  # per sensor ("clean", "noisy"): the calibration dict
    tests: dict  # split -> splits.TestSet
    prefix_lengths: np.ndarray  # (F,) samples seen at each fraction
    train_x: list  # per letter (N, T, D) training features
    dtw_stride: int
    dtw_scale: np.ndarray  # (D,) feature weights of the DTW distance
    dtw_refs: np.ndarray  # (P, m, D) strided, weighted training features
    dtw_ref_y: np.ndarray  # (P,) their letters


_CONTEXT: list = []


def init_worker(ctx: Context) -> None:
    """Set this process's context (the pool's initializer; also called in-process)."""
    _CONTEXT[:] = [ctx]


def _ctx() -> Context:
    if not _CONTEXT:
        raise RuntimeError("the recognition benchmark's worker has no context: "
                           "init_worker(ctx) first")
    return _CONTEXT[0]
