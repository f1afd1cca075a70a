"""A letter's model where and as big as the operator draws it (pure numpy, no bank, no clock).

The Remote recognizes a letter relative to where its pen went down, at the top scale of its
grid (:class:`~teleseg.recognition.scaled.ScaledLetterFilter`) and through the operator's
shared map (:class:`~teleseg.recognition.adapt.SpaceTracker`): in the operator's frame the
letter's features are ``M x`` with ``M = scale * linear`` (positions relative to the start,
velocities, accelerations alike), ``x`` the bank's letter relative to its mean start. A
command that carries ``origin``, ``scale`` and ``linear``
(:mod:`teleseg.protocols.messages`) has the Edge synthesize that model:

* position means ``origin + M (mean - start)``, velocity (and acceleration) means ``M mean``;
* covariances ``B cov B^T`` with ``B`` block-diagonal of ``M`` (one block per feature kind);
* durations, transitions and initial probabilities unchanged (the tempo is its own field).

With ``M = s I`` this is the bench prototype's ``placed_model`` (means times ``s`` about the
start, covariances times ``s**2``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

__all__ = ["feature_map", "place_letter", "placed_position_means", "placement_matrix",
           "position_means"]


def placement_matrix(n_dims: int, scale: float | None = None, linear=None) -> np.ndarray:
    """``M = scale * linear`` (n_dims, n_dims); ``scale`` None: 1, ``linear`` None: the
    identity (``linear`` row-major, n_dims**2 numbers)."""
    M = np.eye(n_dims) if linear is None else np.asarray(linear, float).reshape(n_dims, n_dims)
    return M * (1.0 if scale is None else float(scale))


def feature_map(M: np.ndarray, n_blocks: int) -> np.ndarray:
    """``B``: ``M`` on each of ``n_blocks`` feature blocks (pos, vel, ...), (D, D)."""
    return np.kron(np.eye(n_blocks), np.asarray(M, float))


def place_letter(params, start, origin, scale: float | None = None, linear=None,
                 kinds=("pos", "vel")):
    """``params`` (an HSMMParams of one letter, means (..., K, D)) mapped as the module
    docstring says: the letter begins at ``origin`` instead of ``start`` (its mean start, the
    bank's ``letter_starts``), ``scale * linear`` times its size and shape.

    Parameters
    ----------
    params : HSMMParams, means shape (..., K, D), covs (..., K, D, D)
    start : array, shape (n_dims,), the bank letter's mean start (absolute, cm)
    origin : array, shape (n_dims,), where the operator's letter began (cm)
    scale : float or None (1)
    linear : n_dims**2 numbers, row-major, or None (the identity)
    kinds : the feature blocks of ``D`` (``D = len(kinds) * n_dims``)

    Returns
    -------
    HSMMParams with the same shapes.
    """
    means, B = _placed_means(params, start, origin, scale, linear, kinds)
    return replace(params, means=means, covs=B @ params.covs @ B.T)


def placed_position_means(params, start, origin, scale: float | None = None, linear=None,
                          kinds=("pos", "vel")) -> np.ndarray:
    """``position_means(place_letter(params, ...), kinds, n_dims)`` without the placed
    covariances (what the Edge's workspace check reads, on the control thread)."""
    means, _ = _placed_means(params, start, origin, scale, linear, kinds)
    return _position_block(means, kinds, means.shape[-1] // len(kinds))


def _placed_means(params, start, origin, scale, linear, kinds) -> tuple:
    """The means of :func:`place_letter` and its feature map ``B``."""
    start = np.asarray(start, float).reshape(-1)
    origin = np.asarray(origin, float).reshape(-1)
    d = start.shape[0]
    D = params.means.shape[-1]
    if origin.shape != (d,) or D != len(kinds) * d:
        raise ValueError(f"start and origin must have the letter's {D // max(len(kinds), 1)} "
                         f"coordinates, got {start.shape} and {origin.shape}")
    B = feature_map(placement_matrix(d, scale, linear), len(kinds))
    shift = np.zeros(D)
    if "pos" in kinds:
        k = list(kinds).index("pos") * d
        shift[k:k + d] = origin - B[k:k + d, k:k + d] @ start
    return params.means @ B.T + shift, B


def position_means(params, kinds, n_dims: int) -> np.ndarray:
    """The position means (..., K, n_dims) of ``params`` (empty if it has no positions)."""
    return _position_block(params.means, kinds, n_dims)


def _position_block(means: np.ndarray, kinds, n_dims: int) -> np.ndarray:
    if "pos" not in kinds:
        return np.zeros(means.shape[:-1] + (0,))
    k = list(kinds).index("pos") * n_dims
    return means[..., k:k + n_dims]
