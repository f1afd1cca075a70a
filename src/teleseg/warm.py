"""Imported, loads what a worker process of the calibration needs before its first task:
teleseg's Cloud and recognition, scikit-learn and numba's cached kernels (the recognition's
run once on a tiny hand-made model). The forkserver imports it (:func:`teleseg.pool.mp_context`),
so every worker it forks starts warm; nothing else should. The recognition benchmark's workers
also synthesize: its forkserver imports :mod:`teleseg.bench.warm`, this and the synthesis'
kernels. (Beside the packages, not in one: it loads the Cloud's and the Remote's code alike.)

It trains nothing: scikit-learn's k-means starts an OpenMP pool, and the children forked from
a process that ran one deadlock in their own first k-means.
"""

from __future__ import annotations

import numpy as np
import sklearn.cluster  # noqa: F401  (imported, not run: see above)

from .cloud import train  # noqa: F401
from .models.hsmm import HSMMParams
from .recognition.calibrate import _NLL
from .recognition.engine import default_engine
from .recognition.online import LetterFilter, emission_log_likelihoods, filter_emissions


def warm_up() -> None:
    """Filter a few random sequences with a tiny two-letter model on the compiled engine (if
    installed), Student-t and Gaussian emissions, and temper their log-likelihoods."""
    if default_engine() != "numba":
        return
    L, K, D, Dmax = 2, 3, 4, 6
    A = np.tile(np.eye(K, k=1), (L, 1, 1))
    A[:, -1, -1] = 1.0
    params = HSMMParams(np.tile(np.eye(K)[0], (L, 1)), A,
                        np.arange(L * K * D, dtype=float).reshape(L, K, D) / 10,
                        np.tile(np.eye(D), (L, K, 1, 1)),
                        np.full((L, K, Dmax), 1.0 / Dmax))
    x = np.random.default_rng(0).normal(size=(2, 12, D))
    for dof in (3.0, np.inf):
        em = emission_log_likelihoods(LetterFilter(params, dof=dof), x)
        ll = filter_emissions(params, em)[0]
    _NLL([ll], np.zeros(len(ll), dtype=np.intp)).many((1.0, 2.0))


warm_up()
