"""Calibrate the recognizer's confidence on the training data alone (the Cloud's job).

The per-sample likelihoods of a smooth motion are strongly correlated, so the posterior over
letters computed as if they were independent is far too sure of itself (on 2Dletters a
posterior of 0.99 is right about 95 % of the time). A temperature ``τ`` divides the prefix
log-likelihoods before Bayes' rule; we pick the ``τ`` that minimizes the cross-validated
negative log-likelihood of the true letter over prefixes of 10–100 %, with folds made of the
training demonstrations only (train on the others, recognize the held-out ones). That NLL,
``gap / τ + log Σ_l exp(d_l / τ)`` summed over prefixes (``d_l <= 0`` the letters' distances
to the top one, ``gap`` the true letter's), is convex in ``1 / τ``: along the sorted grid it
falls, then rises, and a bisection on its slope (:func:`first_least`) finds the grid's least
at 8 of :data:`TEMPERATURES`' 31 (9 when the least is one of the first two).

The same cross-validation picks two more of the recognizer's settings, each with its own best
``τ``, by the least held-out negative log-likelihood:

1. the emissions' degrees of freedom ``ν`` (Student-t, ``inf``: Gaussian; see
   :mod:`teleseg.recognition.online`), with the fitted durations. A clean sensor gets heavy
   tails (ν = 3 on 2Dletters), a noisy one keeps the Gaussian (its noise already widens every
   state);
2. then, with that ``ν``, a factor on every state's duration spread
   (:meth:`teleseg.models.hsmm.DurationModel.sharpened`): independently fitted durations make
   the time at which a motion reaches a state too uncertain. When the sharpest factor of the
   grid wins, the grid is extended by halving until a sharper one does no better, so the
   choice is always inside the grid. On 2Dletters the noisy sensor takes 1/2.

One after the other, not on the joint grid: that costs the sum of the grids' sizes, not their
product (on 2Dletters a joint grid of the three ν and the scales 1 to 1/4 picks the same
pair for both sensors). The ``ν`` are walked from the heaviest tails on until a lighter one
is no better (:func:`walk_down`): the Gaussian, the dearest to filter, only when 10 degrees
of freedom beat 3; on NLL curves that fall then rise along the grid (every split of
2Dletters, both sensors) this is the whole grid's choice (``search=False`` filters every
``ν``). The scales' grid is filtered whole: its NLL does not always fall then rise.
"""

from __future__ import annotations

import numpy as np

from ..data.dataset import Dataset
from ..data.features import features, retimed
from ..pool import _close_process_pool, mp_context, process_pool  # noqa: F401
from .online import LetterFilter, SensorNoise, emission_log_likelihoods, filter_emissions

TEMPERATURES = tuple(float(t) for t in np.geomspace(1.0, 1000.0, 31))
DOFS = (3.0, 10.0, float("inf"))
"""Degrees of freedom tried; ``inf`` is the Gaussian."""
DURATION_SCALES = (1.0, 0.5, 0.25, 0.125)
"""Factors on the duration spreads tried; 1 is the fitted model. Below 1/8 the floor of
:data:`teleseg.models.hsmm.SHARPEN_MIN_SIGMA` holds most states on 2Dletters."""
MIN_DURATION_SCALE = 1.0 / 64.0
"""The sharpest factor the calibration extends its grid to (see ``extend``)."""
TEMPO_RANGE = (0.25, 4.0)
"""Speeds the calibration accepts (a letter drawn 4x slower is 4x longer to filter)."""


def check_tempos(tempos) -> tuple[float, ...]:
    """``tempos`` as a tuple of floats, or a ValueError unless it is a non-empty list of speeds
    within :data:`TEMPO_RANGE`."""
    tempos = tuple(float(s) for s in tempos)
    lo, hi = TEMPO_RANGE
    if not tempos or not all(lo <= s <= hi for s in tempos):
        raise ValueError(f"tempos must be speeds from {lo:g} to {hi:g}, got {tempos}")
    return tempos


class _NLL:
    """The mean negative log posterior of the true letters ``y`` (n,) over sequences and
    prefixes of log-likelihoods (n, T, L) tempered by a temperature, at any temperature; the
    mean over several such arrays (one per tempo). What does not depend on the temperature is
    computed once: each prefix's largest log-likelihood and the true letter's gap to it
    (``log p = -gap / tau - log Σ exp((ll - max) / tau)``). :meth:`many` takes every
    temperature in one compiled pass where numba is installed."""

    def __init__(self, logliks, y):
        self._d, self._gap = [], []
        for ll in logliks:
            top = ll.max(-1, keepdims=True)
            self._d.append(ll - top)  # <= 0
            self._gap.append(-np.take_along_axis(self._d[-1], y[:, None, None], -1)[..., 0])

    def __call__(self, tau: float) -> float:
        out = []
        for d, gap in zip(self._d, self._gap, strict=True):
            lse = np.log(np.exp(d / tau).sum(-1))
            out.append(float((gap / tau + lse).mean()))
        return float(np.mean(out))

    def sums(self, temperatures) -> tuple[np.ndarray, np.ndarray]:
        """The sums the means are made of: per tempo (rows) and temperature (columns), the
        sum over sequences and prefixes, and per tempo the number of prefixes. Sums of
        disjoint sets of sequences add up (:func:`_nll_from_sums`); :meth:`many` takes every
        temperature in one compiled pass where numba is installed."""
        from . import _fast

        taus = np.asarray(temperatures, dtype=float)
        out = np.empty((len(self._d), taus.size))
        for j, (d, gap) in enumerate(zip(self._d, self._gap, strict=True)):
            if _fast.numba is None:
                for i, tau in enumerate(taus):
                    out[j, i] = float((gap / tau + np.log(np.exp(d / tau).sum(-1))).sum())
                continue
            L = d.shape[-1]
            _fast.nll_sums(np.ascontiguousarray(d.reshape(-1, L)),
                           np.ascontiguousarray(gap.reshape(-1)), taus, out[j])
        return out, np.array([gap.size for gap in self._gap], dtype=float)

    def many(self, temperatures) -> dict[float, float]:
        """``{tau: self(tau)}`` for every temperature."""
        return _nll_from_sums([self.sums(temperatures)], temperatures)


def _nll_from_sums(parts, temperatures) -> dict[float, float]:
    """``{tau: NLL}`` from the :meth:`_NLL.sums` of disjoint parts of the sequences (the
    folds): per tempo the sum over parts over their count, then the mean over tempos."""
    tot = sum(p[0] for p in parts)
    n = sum(p[1] for p in parts)
    mean = (tot / n[:, None]).mean(0)
    if np.isnan(mean).any():  # the least of the grid would be a NaN
        tau = temperatures[int(np.flatnonzero(np.isnan(mean))[0])]
        raise CalibrationError(f"the held-out NLL is not a number at temperature {tau:g}")
    return {tau: float(v) for tau, v in zip(temperatures, mean, strict=True)}


def _fold_split(dataset: Dataset, folds: int, f: int) -> tuple[dict, dict]:
    """Fold ``f``'s training and held-out demonstrations, per label: demonstration ``i`` is
    held out when ``i % folds == f``."""
    train, test = {}, {}
    for L in dataset:
        idx = np.arange(dataset[L].n_demos)
        train[L] = dataset[L].subset(idx[idx % folds != f])
        test[L] = dataset[L].subset(idx[idx % folds == f])
    return train, test


def can_calibrate(dataset: Dataset, folds: int = 2) -> bool:
    """Whether every fold leaves 2 demonstrations per label for training."""
    n_min = min(dataset[L].n_demos for L in dataset)
    return folds >= 2 and n_min - -(-n_min // folds) >= 2  # fewest left for training


class CalibrationError(ValueError):
    """The data cannot be calibrated (too few demonstrations for the folds, a held-out NLL
    that is not a number)."""


def _check_folds(dataset: Dataset, folds: int) -> None:
    """A :class:`CalibrationError` unless :func:`can_calibrate` (before anything trains)."""
    if not can_calibrate(dataset, folds):
        n_min = min(dataset[L].n_demos for L in dataset)
        raise CalibrationError(f"calibration with {folds} folds needs every fold to leave 2 "
                               f"demonstrations per label for training (fewest per label: "
                               f"{n_min})")


def _fold_banks(dataset: Dataset, config, folds: int, pool=None):
    """The calibration's fold banks, checked for first: trained here (``pool`` None), or
    started in ``pool``; a callable that returns them."""
    _check_folds(dataset, folds)
    if pool is None:
        banks = [train_fold_bank(dataset, config, folds, f) for f in range(folds)]
        return lambda: banks
    futs = [pool.submit(train_fold_bank, dataset, config, folds, f) for f in range(folds)]
    return lambda: [f.result() for f in futs]


def calibrate_beside(dataset: Dataset, config, jobs: int = 2, **kwargs):
    """Start the whole :func:`calibrate_temperature` in :func:`process_pool`, while the caller
    trains the bank itself: its fold banks in two processes, then the calibration in one of
    them (with numba, its folds in two threads), as soon as they are trained, not after the
    caller's bank. Returns a callable that waits for it and returns ``(calibration, seconds
    from this call on)``, raising what it raised (``BrokenProcessPool`` if a worker died: the
    pool is then replaced for the next call, and the caller may calibrate in its own process,
    :func:`timed_calibration`); or None when ``jobs`` <= 1 or the data cannot be calibrated
    (calibrate in this process then)."""
    import time
    from concurrent.futures import ThreadPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    folds = kwargs.get("folds", 2)
    if jobs <= 1 or not can_calibrate(dataset, folds):
        return None
    t0 = time.perf_counter()

    def calibrate():  # in a thread: a worker's start waits for the forkserver's imports
        pool = process_pool(jobs)
        banks = _fold_banks(dataset, config, folds, pool)
        cal = pool.submit(calibrate_temperature, dataset, config, banks=banks(),
                          **kwargs).result()
        return cal, time.perf_counter() - t0

    waiter = ThreadPoolExecutor(1, thread_name_prefix="calibration")
    fut = waiter.submit(calibrate)
    waiter.shutdown(wait=False)  # its thread ends with the calibration

    def result():
        try:
            return fut.result()
        except BrokenProcessPool:
            _close_process_pool()
            raise

    return result


def timed_calibration(dataset: Dataset, config, **kwargs) -> tuple[dict, float]:
    """``calibrate_temperature(dataset, config, **kwargs)`` and the seconds it took."""
    import time

    t0 = time.perf_counter()
    return calibrate_temperature(dataset, config, **kwargs), time.perf_counter() - t0


def train_fold_bank(dataset: Dataset, config, folds: int, f: int):
    """The bank fold ``f`` of the calibration trains with ``config`` on ``dataset`` (every
    demonstration but the held-out ones)."""
    from ..cloud.train import train_bank

    return train_bank(Dataset(dataset.name + f"/cv{f}", _fold_split(dataset, folds, f)[0]),
                      config)


def first_least(n: int, f) -> dict[int, float]:
    """``{i: f(i)}`` for the indices called, the first index of the least of ``f(0) .. f(n -
    1)`` among them (its first least is the whole range's), for values that fall strictly,
    then rise (a plateau at the least allowed): the values of a convex function at
    increasing points, such as the calibration's NLL against ``1 / τ``. A bisection on the
    sign of ``f(i + 1) - f(i)``, about ``2 log2(n)`` calls of ``f`` (a list of indices to a
    list of values; what it returned is not asked again) instead of ``n``.

    >>> seen = first_least(7, lambda idx: [abs(i - 4.2) for i in idx])
    >>> min(sorted(seen), key=seen.get), sorted(seen)
    (4, [3, 4, 5, 6])
    """
    seen: dict[int, float] = {}

    def at(*idx):
        new = [i for i in idx if i not in seen]
        if new:
            seen.update(zip(new, f(new), strict=True))
        return [seen[i] for i in idx]

    lo, hi = 0, n - 1  # the first i with f(i + 1) >= f(i) lies in lo..hi (hi: none does)
    while lo < hi:
        mid = (lo + hi) // 2
        a, b = at(mid, mid + 1)
        if b >= a:
            hi = mid
        else:
            lo = mid + 1
    at(lo)
    return seen


def walk_down(values, f) -> int:
    """Call ``f`` on ``values`` in order until one is no better (no less) than the one
    before: for values that fall and then rise, the last but one (or the last) is the least.
    Returns how many were called (from the grid's first end: 2 when it wins).

    >>> walk_down([3.0, 10.0, float("inf")], {3.0: 0.1, 10.0: 0.2, float("inf"): 0.3}.get)
    2
    """
    prev = None
    for i, v in enumerate(values):
        cur = f(v)
        if prev is not None and cur >= prev:
            return i + 1
        prev = cur
    return len(values)


def calibrate_temperature(dataset: Dataset, config, folds: int = 2,
                          noise: SensorNoise | None = None, start: float = 0.1,
                          temperatures=TEMPERATURES, rng_seed: int = 0,
                          dofs=DOFS, duration_scales=DURATION_SCALES,
                          tempos=(1.0,), extend: bool = True, banks=None,
                          search: bool = True) -> dict:
    """Cross-validated temperature, emission degrees of freedom and duration scale for banks
    trained with ``config`` on ``dataset``.

    Parameters
    ----------
    dataset : the training data; every fold's training part needs two demonstrations of each
        label (4 per label for 2 folds)
    config : TrainConfig
    folds : int, demonstrations ``i`` with ``i % folds == f`` form fold ``f``
    noise : SensorNoise to add to the held-out features (and to the filter), optional
    dofs : degrees of freedom to try (``inf``: Gaussian emissions)
    duration_scales : factors on the duration spreads to try, with the chosen ``dof``
    extend : when the sharpest of ``duration_scales`` wins, try half of it, and so on (to
        :data:`MIN_DURATION_SCALE`), until a sharper one does no better (or no spread changes
        any more: the same model, the same NLL, not filtered again): the chosen scale then
        has a tried neighbour on each side (``nll_by_duration_scale`` lists every one tried)
    tempos : the held-out demonstrations are recognized replayed at each of these speeds
        (:func:`teleseg.data.features.retimed`; 1.1: a tenth faster) and the NLL is the mean
        over them. The default, their own speed only, calibrates for operators who draw like
        the demonstrations; a spread of speeds calibrates for operators who draw faster or
        slower, which keeps the durations looser (see the tempo study of
        :mod:`teleseg.bench.recognition`).
    search : filter the ``dofs`` from the heaviest tails on only until the held-out NLL is no
        better than at the one before (:func:`walk_down`): for NLL curves that fall and then
        rise along the grid, the whole grid's choice; and of the ``temperatures`` compute the
        NLL only where a bisection for its least asks (:func:`first_least`: the NLL is convex
        in ``1 / τ``, so this is the whole grid's choice; 8 or 9 of the 31). False: every ``dof``
        filtered, the NLL at every temperature
    banks : the folds' banks, ``[train_fold_bank(dataset, config, folds, f) for f in
        range(folds)]`` (the default); given, they are not trained again (the calibrations of
        two sensors share them)

    Returns
    -------
    dict, JSON-ready: ``temperature``, ``dof`` (``None`` for the Gaussian), ``duration_scale``,
    ``nll`` (per temperature computed, at the chosen pair), ``nll_by_dof`` (the best over
    temperatures, per tried ``dof``, fitted durations), ``nll_by_duration_scale`` (the same per
    tried scale, chosen ``dof``), ``folds``, ``noise``, ``tempos``
    """
    dofs = tuple(float(v) for v in dofs)
    if not dofs or not all(v > 0 for v in dofs):
        raise ValueError(f"degrees of freedom must be positive (or inf), got {dofs}")
    tempos = check_tempos(tempos)
    duration_scales = tuple(float(k) for k in duration_scales)
    if 1.0 not in duration_scales or not all(0 < k < np.inf for k in duration_scales):
        raise ValueError(f"duration scales must be positive numbers and include 1 (the fitted "
                         f"durations, with which the degrees of freedom are chosen), got "
                         f"{duration_scales}")
    temperatures = tuple(sorted({float(t) for t in temperatures}))
    if not temperatures or not all(0 < t < np.inf for t in temperatures):
        raise ValueError(f"temperatures must be positive numbers, got {temperatures}")
    _check_folds(dataset, folds)
    if banks is None:
        banks = _fold_banks(dataset, config, folds)()
    elif len(banks) != folds:
        raise ValueError(f"{len(banks)} fold banks for {folds} folds")
    rng = np.random.default_rng(rng_seed)
    folds_data = []  # per fold: its bank, held-out features and labels
    for f, bank in enumerate(banks):
        test = _fold_split(dataset, folds, f)[1]
        if sorted(bank.labels) != sorted(test):
            raise ValueError(f"fold bank {f} has labels {list(bank.labels)}, the data "
                             f"{list(test)}")
        pos = np.concatenate([test[L].pos for L in bank.labels])
        xs = []
        for s in tempos:
            x = features(retimed(pos, s), dataset.dt, bank.kinds)
            if noise is not None:
                x = x + rng.uniform(-1, 1, x.shape) * noise.half_widths
            xs.append(x)
        y = np.concatenate([np.full(test[L].n_demos, i) for i, L in enumerate(bank.labels)])
        folds_data.append((bank, xs, y))

    emissions = {}  # (fold, dof) -> per tempo (n, T, L·K): the same for every duration scale

    def held_out_nll(dof: float, scale: float) -> dict:
        """NLL per temperature, recognizing every fold's held-out demonstrations (the mean
        over the tempos)."""
        def fold(i):
            bank, xs, y = folds_data[i]
            params = bank.recognition_hsmm(scale)
            if (i, dof) not in emissions:
                f = LetterFilter(params, noise=noise, dof=dof)
                emissions[i, dof] = [emission_log_likelihoods(f, x) for x in xs]
            ll = [filter_emissions(params, emissions[i, dof][j])[0][:, int(start * x.shape[1]):]
                  for j, x in enumerate(xs)]
            return _NLL(ll, y)

        nlls = _map_folds(fold, len(folds_data))

        def at(idx):  # the NLL at temperatures[i] for i in idx, the folds in their threads
            taus = [temperatures[i] for i in idx]
            return list(_nll_from_sums(_map_folds(lambda i: nlls[i].sums(taus), len(nlls)),
                                       taus).values())

        if not search:
            return dict(zip(temperatures, at(range(len(temperatures))), strict=True))
        # convex in 1 / τ (``gap / τ`` plus a log-sum-exp of ``d / τ``, summed over prefixes):
        # along the sorted grid its values fall, then rise
        seen = first_least(len(temperatures), at)
        return {temperatures[i]: seen[i] for i in sorted(seen)}

    def best_nll(curve: dict) -> float:
        return min(curve.values())

    by_dof: dict[float, dict] = {}
    if search:  # from the heaviest tails on, until a lighter one is no better
        walk_down(sorted(dofs), lambda v: best_nll(by_dof.setdefault(v, held_out_nll(v, 1.0))))
    else:
        by_dof = {v: held_out_nll(v, 1.0) for v in dofs}
    dof = min(by_dof, key=lambda v: best_nll(by_dof[v]))
    by_scale = {1.0: by_dof[dof]}
    same = {}  # the folds' spreads -> the scale first tried with them (a floor: one model)

    def scale_nll(k: float) -> float:
        if k not in by_scale:
            sig = tuple(b.durations.sharpened(k).sigma.tobytes() for b, _, _ in folds_data)
            by_scale[k] = by_scale[same[sig]] if sig in same else held_out_nll(dof, k)
            same.setdefault(sig, k)
        return best_nll(by_scale[k])

    # the scales' grid whole (its NLL does not always fall then rise: on one random split of
    # 2Dletters, noisy sensor, 1/2 beats 1/4 and 1/8 beats both), then extended from its
    # sharpest scale while that one wins, so the choice lies inside the grid
    for k in duration_scales:
        scale_nll(k)
    scale = min(by_scale, key=lambda k: best_nll(by_scale[k]))
    while extend and scale == min(by_scale) and scale / 2 >= MIN_DURATION_SCALE:
        k = scale / 2
        if scale_nll(k) >= scale_nll(scale):
            break  # no better (or every spread at its floor: the same model, equal)
        scale = k
    by_scale = dict(sorted(by_scale.items(), reverse=True))
    nll = by_scale[scale]
    best = min(nll, key=nll.get)
    return {"temperature": best, "dof": None if np.isinf(dof) else dof,
            "duration_scale": scale,
            "nll": {f"{k:.4g}": v for k, v in nll.items()},
            "nll_by_dof": {f"{k:.4g}": min(n.values()) for k, n in by_dof.items()},
            "nll_by_duration_scale": {f"{k:.4g}": min(n.values()) for k, n in by_scale.items()},
            "folds": folds, "noise": None if noise is None else noise.variances.tolist(),
            "tempos": list(tempos)}


_POOL = []


def _map_folds(fn, n: int) -> list:
    """``[fn(i) for i in range(n)]``, the folds side by side in threads where the compiled
    engine runs (it releases the GIL: the kernel work of the two folds on two cores);
    ``TELESEG_CALIBRATION_THREADS=1`` runs them one after the other."""
    import os

    from .engine import default_engine

    threads = min(n, int(os.environ.get("TELESEG_CALIBRATION_THREADS", "2")))
    if threads <= 1 or default_engine() != "numba":
        return [fn(i) for i in range(n)]
    key = (threads, os.getpid())  # a forked child has none of its parent's threads
    if not _POOL or _POOL[0][0] != key:
        from concurrent.futures import ThreadPoolExecutor

        _POOL[:] = [(key, ThreadPoolExecutor(threads, thread_name_prefix="calibrate"))]
    return list(_POOL[0][1].map(fn, range(n)))


def calibrate_sensors(dataset: Dataset, config, sensor: SensorNoise, jobs: int = 2,
                      seed: int = 0, pool=None, **grids) -> dict:
    """:func:`calibrate_temperature` for a clean sensor and for ``sensor``, on the same fold
    banks (trained once), in two processes when ``jobs`` > 1 (the two folds' banks trained
    side by side, then the two sensors). Returns ``{"clean": ..., "noisy": ...}``; the noisy
    one draws its held-out noise with ``seed``. ``pool``: the executor to use (default, for
    ``jobs`` > 1: :func:`process_pool`)."""
    folds = grids.get("folds", 2)
    args = {"clean": dict(grids), "noisy": dict(grids, noise=sensor, rng_seed=seed)}
    ex = pool if pool is not None or jobs <= 1 else process_pool(jobs)
    banks = _fold_banks(dataset, config, folds, ex)()
    if ex is None:
        return {k: calibrate_temperature(dataset, config, banks=banks, **kw)
                for k, kw in args.items()}
    futs = {k: ex.submit(calibrate_temperature, dataset, config, banks=banks, **kw)
            for k, kw in args.items()}
    return {k: f.result() for k, f in futs.items()}
