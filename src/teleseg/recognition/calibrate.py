"""Calibrate the recognizer's confidence on the training data alone (the Cloud's job).

The per-sample likelihoods of a smooth motion are strongly correlated, so the posterior over
letters computed as if they were independent is far too sure of itself (on 2Dletters a
posterior of 0.99 is right about 95 % of the time). A temperature ``τ`` divides the prefix
log-likelihoods before Bayes' rule; we pick the ``τ`` that minimizes the cross-validated
negative log-likelihood of the true letter over prefixes of 10–100 %, with folds made of the
training demonstrations only (train on the others, recognize the held-out ones).

The same cross-validation picks the emissions' degrees of freedom ``ν`` (Student-t, ``inf``:
Gaussian; see :mod:`teleseg.recognition.online`), jointly with ``τ``: the pair of least held-out
negative log-likelihood. A clean sensor gets heavy tails (ν ≈ 3 on 2Dletters), a noisy one keeps
the Gaussian (its noise already widens every state).
"""

from __future__ import annotations

import numpy as np

from ..data.dataset import Dataset
from ..data.features import features
from .online import SensorNoise, recognize_batch

TEMPERATURES = tuple(float(t) for t in np.geomspace(1.0, 1000.0, 31))
DOFS = (3.0, 10.0, float("inf"))
"""Degrees of freedom tried; ``inf`` is the Gaussian."""


def _nll(loglik: np.ndarray, y: np.ndarray, tau: float) -> float:
    z = loglik / tau
    z = z - z.max(-1, keepdims=True)
    logp = z - np.log(np.exp(z).sum(-1, keepdims=True))
    return float(-np.take_along_axis(logp, y[:, None, None].repeat(z.shape[1], 1), -1).mean())


def calibrate_temperature(dataset: Dataset, config, folds: int = 2,
                          noise: SensorNoise | None = None, start: float = 0.1,
                          temperatures=TEMPERATURES, rng_seed: int = 0,
                          dofs=DOFS) -> dict:
    """Cross-validated temperature and emission degrees of freedom for banks trained with
    ``config`` on ``dataset``.

    Parameters
    ----------
    dataset : the training data; every fold's training part needs two demonstrations of each
        label (4 per label for 2 folds)
    config : TrainConfig
    folds : int, demonstrations ``i`` with ``i % folds == f`` form fold ``f``
    noise : SensorNoise to add to the held-out features (and to the filter), optional
    dofs : degrees of freedom to try (``inf``: Gaussian emissions)

    Returns
    -------
    dict, JSON-ready: ``temperature``, ``dof`` (``None`` for the Gaussian), ``nll`` (per tried
    temperature, at the chosen ``dof``), ``nll_by_dof`` (the best over temperatures, per tried
    ``dof``), ``folds``, ``noise``
    """
    from ..cloud.train import train_bank

    n_min = min(dataset[L].n_demos for L in dataset)
    dofs = tuple(float(v) for v in dofs)
    if not dofs or not all(v > 0 for v in dofs):
        raise ValueError(f"degrees of freedom must be positive (or inf), got {dofs}")
    if folds < 2 or n_min - -(-n_min // folds) < 2:  # fewest left for training in a fold
        raise ValueError(f"calibration with {folds} folds needs every fold to leave 2 "
                         f"demonstrations per label for training (fewest per label: {n_min})")
    rng = np.random.default_rng(rng_seed)
    logliks = {v: [] for v in dofs}
    labels = []
    for f in range(folds):
        train = {}
        test = {}
        for L in dataset:
            idx = np.arange(dataset[L].n_demos)
            train[L] = dataset[L].subset(idx[idx % folds != f])
            test[L] = dataset[L].subset(idx[idx % folds == f])
        bank = train_bank(Dataset(dataset.name + f"/cv{f}", train), config)
        x = np.concatenate([features(test[L].pos, dataset.dt, bank.kinds) for L in bank.labels])
        y = np.concatenate([np.full(test[L].n_demos, i) for i, L in enumerate(bank.labels)])
        if noise is not None:
            x = x + rng.uniform(-1, 1, x.shape) * noise.half_widths
        T = x.shape[1]
        for v in dofs:
            r = recognize_batch(bank.hsmm, x, noise=noise, dof=v)
            logliks[v].append(r.log_likelihood[:, int(start * T):])
        labels.append(y)
    y = np.concatenate(labels)
    nll = {}
    for v in dofs:
        ll = np.concatenate(logliks[v])
        nll[v] = {tau: _nll(ll, y, tau) for tau in temperatures}
    by_dof = {v: min(n.values()) for v, n in nll.items()}
    dof = min(by_dof, key=by_dof.get)
    best = min(nll[dof], key=nll[dof].get)
    return {"temperature": best, "dof": None if np.isinf(dof) else dof,
            "nll": {f"{k:.4g}": v for k, v in nll[dof].items()},
            "nll_by_dof": {f"{k:.4g}": v for k, v in by_dof.items()},
            "folds": folds, "noise": None if noise is None else noise.variances.tolist()}
