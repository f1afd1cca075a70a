"""Train the model bank: per label a GMM (space), an HSMM (time) and a stationary-point
segmentation, all labels at once where the math allows (the HSMMs share one batched EM)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import threadpoolctl

from ..data.dataset import DataError, Dataset
from ..data.features import features
from ..models import gmm as gmm_mod
from ..models import hsmm as hsmm_mod
from ..models import segments as seg_mod
from .bank import Bank


@dataclass(frozen=True)
class TrainConfig:
    """Training parameters, stored in the bank.

    Attributes
    ----------
    n_states : HSMM states (and GMM components) per letter
    kinds : features of eq. (1) the models see
    reg : covariance regularization relative to the data variance
    max_iter, tol : EM stopping rule (``tol`` in nats per training sample)
    duration_kind : ``"gaussian"`` or ``"lognormal"``
    duration_margin : ``Dmax = ceil(margin * longest observed state duration)``
    min_duration_cv : floor of a duration's spread, relative to its mean
    gmm_init : ``"time"`` or ``"kmeans"``
    segment_clusters : clusters of the stationary-point model (None: automatic)
    segment_n_init : k-means restarts of the stationary-point model
    seed : for k-means
    """

    n_states: int = 10
    kinds: tuple[str, ...] = ("pos", "vel")
    reg: float = 1e-2
    max_iter: int = 50
    tol: float = 1e-4
    duration_kind: str = "gaussian"
    duration_margin: float = 1.5
    min_duration_cv: float = 0.1
    gmm_init: str = "time"
    segment_clusters: int | None = None
    segment_n_init: int = 3
    seed: int = 0

    def to_json(self) -> dict:
        d = asdict(self)
        d["kinds"] = list(self.kinds)
        return d

    @classmethod
    def from_json(cls, d: dict) -> TrainConfig:
        d = dict(d)
        d["kinds"] = tuple(d["kinds"])
        return cls(**d)


def train_bank(dataset: Dataset, config: TrainConfig = TrainConfig(), progress=None) -> Bank:
    """Learn every label's models from ``dataset``.

    Parameters
    ----------
    dataset : Dataset; every label needs at least 2 demonstrations and ``n_states`` samples
    config : TrainConfig
    progress : callable(stage: str, done: int, total: int), optional

    Returns
    -------
    Bank
    """
    labels = dataset.labels
    K = config.n_states
    for L in labels:
        d = dataset[L]
        if d.n_demos < 2:
            raise DataError(f"label {L!r}: {d.n_demos} demonstration(s); the models need at "
                            f"least 2 ({', '.join(d.sources)})")
        if d.n_samples < K:
            raise DataError(f"label {L!r}: {d.n_samples} samples per demonstration, fewer than "
                            f"the {K} states")
    lens = {dataset[L].n_samples for L in labels}
    if len(lens) > 1:
        raise DataError(f"labels have different numbers of samples {sorted(lens)}; "
                        f"resample them to one length")
    timings = {}
    t0 = time.perf_counter()
    dt = dataset.dt
    n = max(dataset[L].n_demos for L in labels)
    T = lens.pop()
    D = dataset[labels[0]].n_dims * len(config.kinds)
    x = np.zeros((len(labels), n, T, D))
    w = np.zeros((len(labels), n))
    for m, L in enumerate(labels):
        f = features(dataset[L].pos, dt, config.kinds)
        x[m, :len(f)] = f
        x[m, len(f):] = f[0]  # padding, weight 0
        w[m, :len(f)] = 1.0

    def cb(it, obj):
        if progress:
            progress("hsmm", it, config.max_iter)

    fit = hsmm_mod.fit_hsmm(x, K, w, reg=config.reg, max_iter=config.max_iter, tol=config.tol,
                            duration_kind=config.duration_kind,
                            duration_margin=config.duration_margin,
                            min_duration_cv=config.min_duration_cv, callback=cb)
    timings["hsmm_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    gmm, gmm_history, _ = gmm_mod.fit_gmm(x, K, w, init=config.gmm_init, reg=config.reg,
                                          max_iter=config.max_iter, tol=config.tol,
                                          seed=config.seed)
    timings["gmm_s"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    segs = {}
    # k-means of a few dozen events per letter on one OpenMP thread: the same clusters as on
    # several (up to 256 events scikit-learn's Lloyd makes one chunk, nothing is reduced
    # across threads), without the threads' wake-ups and spin-waits, which cost ten times the
    # work itself on a loaded machine (the calibration trains its fold banks in processes
    # beside this one). scikit-learn first: a limit only holds for the OpenMP runtime loaded
    # at the time it is set
    import sklearn.cluster  # noqa: F401

    with threadpoolctl.threadpool_limits(1, user_api="openmp"):
        for m, L in enumerate(labels):
            segs[L] = seg_mod.fit_segments(dataset[L].pos, dt, config.segment_clusters,
                                           seed=config.seed, n_init=config.segment_n_init)
            if progress:
                progress("segments", m + 1, len(labels))
    timings["segments_s"] = time.perf_counter() - t2
    timings["total_s"] = time.perf_counter() - t0
    training = {
        "config": config.to_json(),
        "history": {L: fit.history[m] for m, L in enumerate(labels)},
        "gmm_history": {L: gmm_history[m] for m, L in enumerate(labels)},
        "n_iter": {L: int(fit.n_iter[m]) for m, L in enumerate(labels)},
        "converged": {L: bool(fit.converged[m]) for m, L in enumerate(labels)},
        "timings": timings,
    }
    data_meta = {
        "name": dataset.name,
        "fingerprint": dataset.fingerprint(),
        "n_demos": {L: dataset[L].n_demos for L in labels},
        "n_samples": T,
        # mean first sample per label: where its letters start (teleseg.recognition.adapt)
        "starts": {L: dataset[L].pos[:, 0].mean(0).tolist() for L in labels},
    }
    return Bank(tuple(labels), float(dt), tuple(config.kinds), dataset[labels[0]].n_dims,
                fit.params, fit.durations, gmm, segs, training, data_meta)
