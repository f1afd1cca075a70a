"""Features of eq. (1): position, velocity and acceleration by differentiation.

Velocity is ``np.gradient(pos, dt)`` along time (central differences, one-sided at the ends),
the same rule the 2Dletters files used for their ``vel`` and ``acc`` fields, so features computed
here from their positions equal theirs at ``dt = 0.01 s``. Units: cm, cm/s, cm/s².
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

KINDS = ("pos", "vel", "acc")


def derivatives(pos: np.ndarray, dt: float, order: int = 2, axis: int = -2) -> list[np.ndarray]:
    """``[pos, vel, acc, ...]`` up to ``order`` derivatives along the time ``axis``."""
    if order < 0:
        raise ValueError(f"order must be >= 0, got {order}")
    out = [np.asarray(pos, dtype=float)]
    for _ in range(order):
        if out[-1].shape[axis] < 2:
            raise ValueError("need at least 2 samples to differentiate")
        out.append(np.gradient(out[-1], dt, axis=axis))
    return out


def check_kinds(kinds: Sequence[str]) -> tuple[str, ...]:
    """``kinds`` as a tuple, or a ValueError unless it is a non-empty subset of :data:`KINDS`."""
    kinds = tuple(kinds)
    if not kinds or any(k not in KINDS for k in kinds):
        raise ValueError(f"feature kinds must be a non-empty subset of {KINDS}, got {kinds}")
    return kinds


def check_tempo(tempo: float) -> float:
    """``tempo`` as a float, or a ValueError unless it is a finite positive speed."""
    tempo = float(tempo)
    if not (np.isfinite(tempo) and tempo > 0):
        raise ValueError(f"tempo must be a positive number, got {tempo}")
    return tempo


def features(pos: np.ndarray, dt: float, kinds: Sequence[str] = ("pos", "vel")) -> np.ndarray:
    """Stack the requested ``kinds`` of eq. (1) along the last axis.

    Parameters
    ----------
    pos : array, shape (..., n_samples, n_dims)
    dt : float, seconds
    kinds : subset of ``("pos", "vel", "acc")`` in any order

    Returns
    -------
    xi : array, shape (..., n_samples, n_dims * len(kinds))
    """
    kinds = check_kinds(kinds)
    order = max(KINDS.index(k) for k in kinds)
    ders = derivatives(pos, dt, order)
    return np.concatenate([ders[KINDS.index(k)] for k in kinds], axis=-1)


def feature_names(kinds: Sequence[str], n_dims: int = 2) -> list[str]:
    """Column names, e.g. ``['x', 'y', 'vx', 'vy']``."""
    axes = "xyz"[:n_dims] if n_dims <= 3 else [f"q{i}" for i in range(n_dims)]
    prefix = {"pos": "", "vel": "v", "acc": "a"}
    return [prefix[k] + a for k in kinds for a in axes]


def tempo_factors(kinds: Sequence[str], n_dims: int, tempo: float) -> np.ndarray:
    """Per-feature factors, shape (n_dims * len(kinds),), that turn the features of a motion
    into those of the same motion drawn ``tempo`` times as fast: 1 on positions, ``tempo`` on
    velocities, ``tempo²`` on accelerations (what :func:`retimed` does to :func:`features`,
    up to the differentiation's error)."""
    tempo = check_tempo(tempo)
    return np.repeat([tempo ** KINDS.index(k) for k in check_kinds(kinds)], n_dims)


def time_normalize(seg: np.ndarray, m: int) -> np.ndarray:
    """Linearly time-normalise ``seg`` (..., L, n_dims) to ``m`` samples (endpoints kept)."""
    seg = np.asarray(seg, dtype=float)
    src = np.linspace(0.0, 1.0, seg.shape[-2])
    dst = np.linspace(0.0, 1.0, m)
    flat = seg.reshape((-1,) + seg.shape[-2:])
    out = np.stack([np.column_stack([np.interp(dst, src, q[:, d]) for d in range(q.shape[1])])
                    for q in flat])
    return out.reshape(seg.shape[:-2] + (m, seg.shape[-1]))


def retimed(pos: np.ndarray, tempo: float) -> np.ndarray:
    """Positions (..., T, d) drawn ``tempo`` times as fast and sampled at the same rate:
    :func:`time_normalize` to ``round(T / tempo)`` samples (at least 2)."""
    tempo = check_tempo(tempo)
    T = np.shape(pos)[-2]
    if T < 2:
        raise ValueError("need at least 2 samples to retime")
    return time_normalize(pos, max(2, int(round(T / tempo))))
