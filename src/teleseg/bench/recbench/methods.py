"""The methods compared, each a task over a slice of one split x condition: teleseg's
filter (with synthesis), hmmlearn's GaussianHMM and 1-nearest-neighbour open-end DTW.

Tasks read the benchmark's data from the worker's :class:`~.context.Context` (set by the
pool's initializer, so they run the same under the fork, forkserver and spawn start methods).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..baselines import hmmlearn_models
from .context import _ctx
from .splits import paper_sensor

SYNTH_DRAWS = 1
"""Noise draws per demo whose synthesis error is computed in the noisy condition (budget)."""
METHODS = ("teleseg", "teleseg-noiseaware-on-clean", "hmmlearn", "hmmlearn-noiseaware", "dtw")
DTW_STRIDE = 2
QUICK_DTW_STRIDE = 4
TELESEG_CHUNK = 48
HMMLEARN_CHUNK = 256
DTW_CHUNK = 96


@dataclass
class Chunk:
    """Per-sequence results of one method on a slice of one split x condition."""

    key: tuple  # (method, split, condition)
    lo: int
    pred: np.ndarray  # (M, F) most likely letter at each prefix (-1 at t = 0)
    rank: np.ndarray  # (M, F) number of letters ranked above the true one
    synth: np.ndarray | None  # (M, F) synthesis error (nan where undefined)
    top: np.ndarray  # (M, T) most likely letter after every sample
    ptop: np.ndarray | None  # (M, T) its posterior
    extra: dict
    synth_edge: np.ndarray | None = None  # (M, F) the same on the Edge's path (edgepath)


def _rank_of_true(score: np.ndarray, y: np.ndarray, larger_is_better: bool = True):
    true = score[np.arange(len(y)), y][:, None]
    if larger_is_better:
        return (score > true).sum(-1)
    return (score < true).sum(-1)


def _teleseg_task(key, lo, hi, noise_aware: bool, synth_n: int) -> Chunk:
    """teleseg on sequences ``lo:hi``; synthesis for the sequences with index < ``synth_n``,
    from the filter's belief and on the Edge's path (:mod:`.edgepath`)."""
    from ...recognition.online import LetterFilter
    from ...synthesis.lqt import LQTError
    from .edgepath import belief_error, edge_error

    _, split, cond = key
    bank, ts = _ctx().bank, _ctx().tests[split]
    X = ts.x(cond)[lo:hi]
    y = ts.labels(cond)[lo:hi]
    demo = ts.demos(cond)[lo:hi]
    M, T, _ = X.shape
    tl = _ctx().prefix_lengths
    F = len(tl)
    noise = paper_sensor(bank.kinds, bank.n_dims) if noise_aware else None
    cal = _ctx().calibrations["noisy" if noise_aware else "clean"]
    f = LetterFilter.from_bank(bank.with_calibration(cal), noise, batch_shape=(M,))
    params = [bank.hsmm[i] for i in range(len(bank.labels))]
    pred = np.full((M, F), -1)
    rank = np.full((M, F), -1)
    synth = synth_n > lo
    syn = np.full((M, F), np.nan) if synth_n > 0 else None
    syn_edge = np.full((M, F), np.nan) if synth_n > 0 else None
    states = np.empty((M, T, len(bank.labels)), dtype=np.int16) if synth else None
    times = np.arange(T) * bank.dt  # operator time of every sample (the Remote's timeline)
    top = np.empty((M, T), dtype=np.int16)
    ptop = np.empty((M, T))
    want: dict[int, list[int]] = {}
    for i, t in enumerate(tl):
        want.setdefault(int(t), []).append(i)
    ar = np.arange(M)
    failures = 0
    t_synth = 0.0
    for t in range(T):
        r = f.update(X[:, t])
        top[:, t] = r.top
        ptop[:, t] = r.posterior[ar, r.top]
        if states is not None:
            states[:, t] = r.state
        n = t + 1
        if n not in want:
            continue
        rk = _rank_of_true(r.log_likelihood, y)
        alpha = f.alpha() if synth and n < T else None
        t0 = time.perf_counter()
        errs = np.full(M, np.nan)
        errs_edge = np.full(M, np.nan)
        if alpha is not None:
            for m in range(min(M, synth_n - lo)):
                L = int(r.top[m])
                d = demo[m]
                x0, rest = ts.state[d, n - 1], ts.pos[d, n:]
                try:
                    errs[m] = belief_error(params[L], alpha[m, L], x0, rest, bank.dt,
                                           bank.kinds)
                except (LQTError, ValueError):
                    failures += 1
                try:
                    errs_edge[m] = edge_error(bank, bank.labels[L], states[m, :n, L],
                                              times[:n], x0, rest)
                except (LQTError, ValueError):
                    failures += 1
        t_synth += time.perf_counter() - t0
        for i in want[n]:
            pred[:, i] = r.top
            rank[:, i] = rk
            if syn is not None:
                syn[:, i] = errs
                syn_edge[:, i] = errs_edge
    return Chunk(key, lo, pred, rank, syn, top, ptop,
                 {"synth_failures": failures, "synth_s": t_synth}, syn_edge)


def _hmmlearn_fit_task(m: int, n_iter: int, tol_per_sample: float, reg: float):
    from ..baselines import fit_hmmlearn

    logging.getLogger("hmmlearn").setLevel(logging.ERROR)
    model = fit_hmmlearn(_ctx().train_x[m], _ctx().bank.n_states, reg, n_iter, tol_per_sample)
    return (model.startprob_.copy(), model.transmat_.copy(), model.means_.copy(),
            model.covars_.copy(), int(model.monitor_.iter))


def hmmlearn_prefix_loglik(models, X: np.ndarray) -> np.ndarray:
    """Prefix log-likelihoods ``log p(x_1..t | letter)`` of every sequence, (M, T, L), from one
    forward pass per letter per sequence (row t - 1 equals ``model.score(x[:t])``)."""
    from hmmlearn import _hmmc
    from scipy.special import logsumexp

    M, T, D = X.shape
    out = np.empty((M, T, len(models)))
    flat = X.reshape(M * T, D)
    for j, model in enumerate(models):
        logf = model._compute_log_likelihood(flat).reshape(M, T, -1)
        fwd = np.empty_like(logf)
        for m in range(M):
            fwd[m] = _hmmc.forward_log(model.startprob_, model.transmat_, logf[m])[1]
        out[:, :, j] = logsumexp(fwd, axis=-1)
    return out


def _hmmlearn_task(key, lo, hi, params, noise_aware: bool) -> Chunk:
    _, split, cond = key
    bank, ts = _ctx().bank, _ctx().tests[split]
    X = ts.x(cond)[lo:hi]
    y = ts.labels(cond)[lo:hi]
    nv = None
    if noise_aware:
        nv = paper_sensor(bank.kinds, bank.n_dims).variances
    models = hmmlearn_models(params, nv)
    lp = hmmlearn_prefix_loglik(models, X)  # (M, T, L)
    M, T, L = lp.shape
    tl = _ctx().prefix_lengths
    F = len(tl)
    pred = np.full((M, F), -1)
    rank = np.full((M, F), -1)
    top = lp.argmax(-1)
    best = lp.max(-1, keepdims=True)
    post = np.exp(lp - best)
    post /= post.sum(-1, keepdims=True)
    ptop = np.take_along_axis(post, top[..., None], -1)[..., 0]
    for i, t in enumerate(tl):
        if t > 0:
            pred[:, i] = top[:, t - 1]
            rank[:, i] = _rank_of_true(lp[:, t - 1], y)
    extra = {}
    if lo == 0:  # check the lattice against score on a few prefixes
        diffs = []
        for m in range(min(2, M)):
            for t in (1, T // 3, T):
                for j in (int(y[m]), (int(y[m]) + 1) % L):
                    diffs.append(abs(models[j].score(X[m, :t]) - lp[m, t - 1, j]))
        extra["score_check"] = float(max(diffs))
    return Chunk(key, lo, pred, rank, None, top.astype(np.int16), ptop, extra)


def dtw_prefix_costs(Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Open-end asymmetric DTW cost of every prefix of every query against every reference.

    ``Q`` (M, n, d) queries, ``R`` (P, m, d) references -> (M, n, P): entry ``[q, i, p]`` is
    ``dtw(Q[q, :i + 1], R[p], step_pattern=asymmetric, open_end=True).distance`` of
    dtw-python (Euclidean local distance): ``g[i, j] = d(i, j) + min(g[i-1, j], g[i-1, j-1],
    g[i-1, j-2])``, ``g[0, 0] = d(0, 0)``, ``g[0, j > 0] = inf``; the open-end distance of prefix
    ``i + 1`` is ``min_j g[i, j]``.
    """
    Q = np.asarray(Q, dtype=np.float32)
    R = np.asarray(R, dtype=np.float32)
    M, n, d = Q.shape
    P, m, _ = R.shape
    Rf = R.reshape(P * m, d)
    rr = (Rf * Rf).sum(-1)
    out = np.empty((M, n, P), dtype=np.float32)
    g = None
    for i in range(n):
        q = Q[:, i]
        d2 = (q * q).sum(-1)[:, None] + rr[None] - 2.0 * (q @ Rf.T)
        np.maximum(d2, 0.0, out=d2)
        dist = np.sqrt(d2, out=d2).reshape(M, P, m)
        if g is None:
            g = np.full((M, P, m), np.inf, dtype=np.float32)
            g[..., 0] = dist[..., 0]
        else:
            best = g.copy()
            np.minimum(best[..., 1:], g[..., :-1], out=best[..., 1:])
            np.minimum(best[..., 2:], g[..., :-2], out=best[..., 2:])
            g = np.add(best, dist, out=best)
        out[:, i] = g.min(-1)
    return out


def _dtw_task(key, lo, hi) -> Chunk:
    _, split, cond = key
    ts = _ctx().tests[split]
    stride, scale = _ctx().dtw_stride, _ctx().dtw_scale
    refs, ref_y = _ctx().dtw_refs, _ctx().dtw_ref_y
    n_letters = len(_ctx().bank.labels)
    X = ts.x(cond)[lo:hi]
    y = ts.labels(cond)[lo:hi]
    M, T, _ = X.shape
    Q = X[:, ::stride] * scale
    cost = dtw_prefix_costs(Q, refs)  # (M, n, P)
    cls = np.full(cost.shape[:2] + (n_letters,), np.inf, dtype=np.float32)
    for j in range(n_letters):
        sel = ref_y == j
        if sel.any():
            cls[..., j] = cost[..., sel].min(-1)
    rows = (np.arange(1, T + 1) - 1) // stride  # strided prefix of every full prefix
    top = cls.argmin(-1)[:, rows]
    tl = _ctx().prefix_lengths
    F = len(tl)
    pred = np.full((M, F), -1)
    rank = np.full((M, F), -1)
    for i, t in enumerate(tl):
        if t > 0:
            r = rows[t - 1]
            pred[:, i] = top[:, t - 1]
            rank[:, i] = _rank_of_true(cls[:, r], y, larger_is_better=False)
    return Chunk(key, lo, pred, rank, None, top.astype(np.int16), None, {})


def dtw_check(n_pairs: int = 3) -> float | None:
    """Max |difference| between :func:`dtw_prefix_costs` and dtw-python on a few pairs."""
    try:
        from dtw import asymmetric, dtw
    except ImportError:
        return None
    ts = _ctx().tests["heldout"]
    stride, scale, refs = _ctx().dtw_stride, _ctx().dtw_scale, _ctx().dtw_refs
    Q = ts.x("noisy")[:n_pairs, ::stride] * scale
    R = refs[::max(1, len(refs) // n_pairs)][:n_pairs]
    cost = dtw_prefix_costs(Q, R)
    n = Q.shape[1]
    diffs = []
    for q in range(len(Q)):
        for p in range(len(R)):
            for i in (2, n // 4, n // 2, n - 1):
                ref = dtw(Q[q, :i + 1].astype(float), R[p].astype(float),
                          step_pattern=asymmetric, open_end=True, distance_only=True).distance
                diffs.append(abs(ref - float(cost[q, i, p])) / max(1.0, abs(ref)))
    return float(max(diffs))


def _timed_task(fn, *args) -> Chunk:
    """Run a task and record its CPU time in ``extra["cpu_s"]``."""
    t0 = time.process_time()
    out = fn(*args)
    if isinstance(out, Chunk):
        out.extra["cpu_s"] = time.process_time() - t0
    return out
