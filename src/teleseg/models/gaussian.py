"""Multivariate normal (and Student-t) densities, batched, and covariance hygiene.

The one seam for emissions (hmmlearn's ``_compute_log_likelihood``): every model here turns
samples into a ``(..., n_samples, n_states)`` array of log-densities with :func:`log_mvn`, and the
inference cores in :mod:`teleseg.models.hmm` and :mod:`teleseg.models.hsmm` take only that array.
"""

from __future__ import annotations

import numpy as np

LOG_2PI = float(np.log(2.0 * np.pi))

LOG_MVN_BLOCK = 1 << 17
"""Elements of one (..., block of samples, K) array of :func:`log_mvn` (1 MiB): the passes over
a block find it in cache (twice as fast as whole arrays for the 26 letters' training set)."""
LOG_MVN_DIRECT = 2048
"""Outputs of :func:`log_mvn` up to which it whitens every sample for every state in one
batched product (a few calls; for one sample of 26 letters' 260 states 43 µs against 78 µs
one coordinate at a time), beyond which one coordinate at a time, in blocks."""


class CovarianceError(ValueError):
    """A covariance matrix that is not symmetric positive definite."""


def precision_cholesky(covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Factor covariances for fast log-densities.

    Parameters
    ----------
    covs : array, shape (..., n_states, n_features, n_features)

    Returns
    -------
    inv_chol : array, same shape
        ``inv(L)`` where ``covs = L @ L.T``; ``maha = ||inv_chol @ (x - mu)||²``.
    log_det : array, shape (..., n_states)
        ``log |covs|``.
    """
    try:
        chol = np.linalg.cholesky(covs)
    except np.linalg.LinAlgError as exc:
        raise CovarianceError("covariance is not positive definite") from exc
    d = covs.shape[-1]
    eye = np.broadcast_to(np.eye(d), covs.shape)
    inv_chol = np.linalg.solve(chol, eye)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)
    return inv_chol, log_det


def log_mvn(x: np.ndarray, means: np.ndarray, covs: np.ndarray | None = None,
            factors: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Log-density of every sample under every Gaussian.

    Parameters
    ----------
    x : array, shape (..., n_samples, n_features)
        Leading axes broadcast against the leading axes of ``means`` (e.g. one model per letter:
        ``x`` of shape (n_letters, n_seqs, n_samples, n_features) with ``means`` of shape
        (n_letters, 1, n_states, n_features)).
    means : array, shape (..., n_states, n_features)
    covs : array, shape (..., n_states, n_features, n_features), optional if ``factors`` given
    factors : output of :func:`precision_cholesky`, to reuse across calls

    Returns
    -------
    log_prob : array, shape (..., n_samples, n_states)
    """
    if factors is None:
        factors = precision_cholesky(covs)
    inv_chol, log_det = factors
    d = means.shape[-1]
    if (x.size // d) * (means.size // d) <= LOG_MVN_DIRECT:  # at least the outputs' number
        # y = inv(L) (x - mu) in batched products
        w = np.swapaxes(inv_chol, -1, -2)  # (..., K, D, D)
        y = np.matmul(x[..., None, :, :], w) - np.matmul(means[..., :, None, :], w)
        maha = np.swapaxes(np.einsum("...i,...i->...", y, y), -1, -2)  # (..., T, K)
        return -0.5 * (maha + d * LOG_2PI + log_det[..., None, :])
    batch = np.broadcast_shapes(inv_chol.shape[:-3], means.shape[:-2], log_det.shape[:-1])
    fold = (x.ndim == len(batch) + 2 and x.ndim >= 3 and batch[-1] == 1 and x.shape[-3] > 1
            and x.shape[:-3] == batch[:-1])  # the models' axes as they are: none broadcast
    if fold:  # sequences sharing one model (..., N, T, D) against (..., 1, K, D): N * T samples
        inv_chol, means, log_det = (np.take(np.broadcast_to(a, batch + a.shape[a.ndim - n:]), 0,
                                            axis=len(batch) - 1)
                                    for a, n in ((inv_chol, 3), (means, 2), (log_det, 1)))
        shape, batch = x.shape, batch[:-1]
        x = x.reshape(shape[:-3] + (shape[-3] * shape[-2], d))
    # whiten samples and means with inv(L), one coordinate at a time: y_i = (x @ V_i) - (mu
    # whitened)_i, with V_i[j, k] = inv(L_k)[i, j] (lower triangular: only j <= i), so every
    # array is (..., T, K), in the output's layout, and no (..., K, T, D) temporary is made
    v = np.moveaxis(inv_chol, -3, -1)  # (..., D_i, D_j, K)
    mw = np.einsum("...kij,...kj->...ik", inv_chol, means)[..., None, :]  # (..., D_i, 1, K)
    const = d * LOG_2PI + log_det[..., None, :]
    out_batch = np.broadcast_shapes(x.shape[:-2], batch)
    n, k = x.shape[-2], means.shape[-2]
    out = np.empty(out_batch + (n, k))
    # blocks of samples whose (..., block, K) arrays stay in cache between the passes
    block = max(1, LOG_MVN_BLOCK // max(1, int(np.prod(out_batch)) * k))
    for s in range(0, n, block):
        xb, maha = x[..., s:s + block, :], out[..., s:s + block, :]
        np.subtract(np.matmul(xb[..., :1], v[..., 0, :1, :]), mw[..., 0, :, :], out=maha)
        maha *= maha
        for i in range(1, d):
            y = np.matmul(xb[..., :i + 1], v[..., i, :i + 1, :])
            y = np.subtract(y, mw[..., i, :, :], out=y if y.shape == maha.shape else None)
            y *= y
            maha += y
        maha += const
        maha *= -0.5
    return out.reshape(shape[:-1] + (k,)) if fold else out


def student_t_constant(dof: float, n_features: int, log_det: np.ndarray) -> np.ndarray:
    """Log normalizer of a ``d``-variate Student-t with ``dof`` degrees of freedom and scale
    matrices of log-determinant ``log_det``."""
    from scipy.special import gammaln

    d = n_features
    return (gammaln(0.5 * (dof + d)) - gammaln(0.5 * dof) - 0.5 * d * np.log(dof * np.pi)
            - 0.5 * np.asarray(log_det))


def log_student_t(x: np.ndarray, means: np.ndarray, scales: np.ndarray, dof: float) -> np.ndarray:
    """Log-density of every sample under every multivariate Student-t, as :func:`log_mvn`.

    ``scales`` are the scale matrices (the covariance is ``scales * dof / (dof - 2)`` for
    ``dof > 2``); ``dof = inf`` is the Gaussian :func:`log_mvn`. The density falls off as
    ``(1 + maha / dof) ** (-(dof + d) / 2)``: a sample far from a state costs it the log of its
    distance, not the square, which is what makes it robust to a motion that strays further
    from a state than the training demonstrations did.
    """
    if not dof > 0:
        raise ValueError(f"degrees of freedom must be positive, got {dof}")
    if np.isinf(dof):
        return log_mvn(x, means, scales)
    inv_chol, log_det = precision_cholesky(scales)
    d = means.shape[-1]
    # the Mahalanobis distances, recovered from the Gaussian log-density with unit constant
    maha = -2.0 * log_mvn(x, means, factors=(inv_chol, np.zeros_like(log_det))) - d * LOG_2PI
    const = student_t_constant(dof, d, log_det)[..., None, :]
    return const - 0.5 * (dof + d) * np.log1p(np.maximum(maha, 0.0) / dof)


def regularize(covs: np.ndarray, reg: np.ndarray | float) -> np.ndarray:
    """Symmetrize and add ``reg`` (scalar or per-feature vector) to the diagonal."""
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    d = covs.shape[-1]
    return covs + np.eye(d) * np.broadcast_to(np.asarray(reg, dtype=float), (d,))


def check_covariances(covs: np.ndarray, name: str = "covariances") -> None:
    """Raise :class:`CovarianceError` unless every matrix is finite, symmetric and PD."""
    covs = np.asarray(covs)
    if covs.ndim < 2 or covs.shape[-1] != covs.shape[-2]:
        raise CovarianceError(f"{name}: expected (..., d, d) matrices, got shape {covs.shape}")
    if not np.all(np.isfinite(covs)):
        raise CovarianceError(f"{name}: contains NaN or inf")
    scale = np.maximum(np.abs(covs).max(axis=(-1, -2), keepdims=True), 1e-300)
    if np.any(np.abs(covs - np.swapaxes(covs, -1, -2)) > 1e-8 * scale):
        raise CovarianceError(f"{name}: not symmetric")
    try:
        np.linalg.cholesky(covs)
    except np.linalg.LinAlgError as exc:
        raise CovarianceError(f"{name}: not positive definite") from exc
