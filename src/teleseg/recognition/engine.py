"""The online HSMM engine behind :class:`teleseg.recognition.LetterFilter`: every letter's
forward variable over (state, *elapsed* duration), for many sessions at once.

The form
--------
``β_t(k, e) = p(z_t = k, the segment of k has lasted e samples, x_1..t)``. One step: every
segment either goes on, with probability ``S(e+1) / S(e)`` (``S(e) = P(d >= e)``, the
survival of the state's duration), or ends, with the hazard ``p(e) / S(e)``; the mass that
ends enters the next states (the transition matrix) at ``e = 1``; the sample's emission
multiplies every entry of a state alike. It is the remaining-duration recursion of
:mod:`teleseg.models.hsmm` regrouped: ``α(k, r) = Σ_e β(k, e) p(e + r - 1) / S(e)``
(:func:`alpha_from_log_beta`). Its gain: a duration's probability is paid one step at a time,
as the segment lives it, instead of being multiplied into a new segment for its whole
future when it starts. An operator at half the models' tempo on sharp durations needs
durations whose probabilities are far below the smallest double; the remaining-duration
form stored them at once and lost them, the elapsed form multiplies ratios of survivals
(computed from log-survival differences, :func:`duration_tables`) that stay in range.

Why some entries are kept as logarithms
---------------------------------------
Measured on 2Dletters (operators at 0.5x and 2x, durations x1/16, the noisy sensor's
Gaussian emissions): within one state the entries' ratios span far more than a double's
range (a segment that has outlived its duration's mean by many spreads against one that has
just started), and the entry that is smallest now can be the one every later path needs. A
linear-space filter that drops what underflows (each letter renormalized every step, or each
state) was up to 117 nats off on the *top* letter, and the top letter changed. So nothing is
dropped: each state has its own log scale (the emission is an addition to it), its entries
are plain doubles relative to it, and an entry out of their range is stored as its logarithm
instead. A sum over a state's entries (its mass, the mass that ends) is taken in linear space
only when what that may leave out is below ``1e-17`` of the sum, else again in log space, so
it is exact to double precision, and every entry stays for the steps to come.

Two implementations give the same numbers (tested against each other and against the
log-space and brute-force oracles of :mod:`teleseg.models.hsmm`):

* :class:`NumpyEngine`: the same recursion with every entry a logarithm, whole arrays at a
  time; needs nothing but numpy; the reference and the fallback.
* :class:`NumbaEngine` (the ``fast`` extra, ``pip install teleseg[fast]``): the scheme above,
  compiled (:mod:`._fast`), with the entries kept by the sample their segment started at:
  ``β(k, e) = exp(G_k) w_s S(e)``, so that a segment's weight ``w_s`` never changes while it
  lives and one step of a state is two dot products of its weights with the duration tables,
  over the start samples it holds. Whole sequences go through in one call
  (:meth:`NumbaEngine.run`, used by :func:`~teleseg.recognition.online.recognize_batch` and
  the calibration). :func:`default_engine` picks it when numba imports.
"""

from __future__ import annotations

import os

import numpy as np

from ..models import hsmm
from . import _fast
from ._fast import numba  # numba: None without the fast extra


def duration_tables(duration_pmf: np.ndarray) -> dict[str, np.ndarray]:
    """Per state and elapsed duration ``e = 1..Dmax`` (index ``e - 1``): ``log_go`` =
    log S(e+1) - log S(e) (the segment goes on), ``log_end`` = log p(e) - log S(e) (it ends),
    their exponentials ``go`` and ``end``, and ``log_surv`` = log S(e). ``S`` is summed from
    the tail in log space, so a survival far below the smallest double keeps its digits.
    Elapsed durations the pmf cannot reach (S = 0) get -inf (0)."""
    p = np.asarray(duration_pmf, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        lp = np.log(p)
        ls = np.logaddexp.accumulate(lp[..., ::-1], -1)[..., ::-1]
        nxt = np.concatenate([ls[..., 1:], np.full(ls.shape[:-1] + (1,), -np.inf)], -1)
        reach = np.isfinite(ls)
        log_go = np.where(reach, nxt - ls, -np.inf)
        log_end = np.where(reach, lp - ls, -np.inf)
    log_go = np.minimum(log_go, 0.0)  # rounding: a ratio of survivals is at most 1
    log_end = np.minimum(log_end, 0.0)
    return {"log_go": log_go, "log_end": log_end, "go": np.exp(log_go), "end": np.exp(log_end),
            "log_surv": ls}


def _logsumexp(a: np.ndarray, axis) -> np.ndarray:
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.sum(np.exp(a - m), axis=axis)) + np.squeeze(m, axis)


class NumpyEngine:
    """Log-space elapsed-duration filter over ``n`` sessions, numpy only (see the module
    docstring). ``log_beta`` (n, L, K, Dmax), index ``e - 1``, normalized per letter."""

    name = "numpy"

    def __init__(self, params: hsmm.HSMMParams, n_sessions: int):
        tab = duration_tables(params.duration_pmf)
        self._log_go, self._log_end = tab["log_go"], tab["log_end"]
        with np.errstate(divide="ignore"):
            self._log_pi = np.log(np.asarray(params.initial_probs, dtype=float))
            self._log_a = np.log(np.asarray(params.transition_matrix, dtype=float))
        L, K, D = params.duration_pmf.shape
        self.shape = (L, K, D)
        self.n = int(n_sessions)
        self.log_beta = np.full((self.n, L, K, D), -np.inf)
        self.loglik = np.zeros((self.n, L))
        self.probs = np.zeros((self.n, L, K))
        self.t = np.zeros(self.n, dtype=np.int64)

    def reset(self, idx) -> None:
        self.log_beta[idx] = -np.inf
        self.loglik[idx] = 0.0
        self.probs[idx] = 0.0
        self.t[idx] = 0

    def step(self, ll: np.ndarray, idx) -> None:
        """One sample for sessions ``idx`` (an index array), ``ll`` (len(idx), L, K)."""
        lb = self.log_beta[idx]
        first = self.t[idx] == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            ended = _logsumexp(lb + self._log_end, -1)  # (m, L, K)
            new = np.full_like(lb, -np.inf)
            new[..., 1:] = lb[..., :-1] + self._log_go[..., :-1]
            new[..., 0] = _logsumexp(ended[..., :, None] + self._log_a, -2)
            new[first] = -np.inf
            new[first, ..., 0] = self._log_pi
            new += ll[..., None]
            norm = _logsumexp(_logsumexp(new, -1), -1)  # (m, L)
            alive = np.isfinite(norm)
            new = np.where(alive[..., None, None], new - norm[..., None, None], -np.inf)
            probs = np.exp(_logsumexp(new, -1))
        self.log_beta[idx] = new
        self.loglik[idx] += np.where(alive, norm, -np.inf)
        self.probs[idx] = probs
        self.t[idx] += 1


def alpha_from_log_beta(log_beta: np.ndarray, duration_pmf: np.ndarray) -> np.ndarray:
    """The remaining-duration forward variable of :mod:`teleseg.models.hsmm` (``[..., r - 1]``,
    remaining duration r) from the elapsed one: ``α(k, r) = Σ_e β(k, e) p(e + r - 1) / S(e)``,
    normalized per letter. ``log_beta`` (..., L, K, Dmax), ``duration_pmf`` (L, K, Dmax)."""
    p = np.asarray(duration_pmf, dtype=float)
    D = p.shape[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        lp = np.log(p)
        ls = np.logaddexp.accumulate(lp[..., ::-1], -1)[..., ::-1]
        m = log_beta.max((-1, -2), keepdims=True)
        m = np.where(np.isfinite(m), m, 0.0)
        w = np.exp(log_beta - m)  # (..., L, K, D), relative to each letter's largest entry
    out = np.zeros(w.shape)
    for e in range(1, D + 1):  # entries that have lasted e samples: p(e + r - 1 | d >= e)
        we = w[..., e - 1]
        if not we.any():
            continue
        with np.errstate(invalid="ignore"):
            cond = np.exp(lp[..., e - 1:] - ls[..., e - 1:e])  # (L, K, D - e + 1)
        cond = np.where(np.isfinite(ls[..., e - 1:e]), cond, 0.0)
        out[..., :D - e + 1] += we[..., None] * cond
    total = out.sum((-1, -2), keepdims=True)
    return out / np.where(total > 0, total, 1.0)


# --------------------------------------------------------------------------------------------
# compiled engine
# --------------------------------------------------------------------------------------------
def numba_available() -> bool:
    return numba is not None


def default_engine() -> str:
    """``numba`` where it imports, else ``numpy``; ``TELESEG_ENGINE`` overrides."""
    want = os.environ.get("TELESEG_ENGINE", "").strip().lower()
    if want in ("numpy", "numba"):
        if want == "numba" and numba is None:
            raise RuntimeError("TELESEG_ENGINE=numba, but numba is not installed "
                               "(pip install teleseg[fast])")
        return want
    if want:
        raise ValueError(f"TELESEG_ENGINE must be numpy or numba, got {want!r}")
    return "numba" if numba is not None else "numpy"


class NumbaEngine:
    """The compiled engine (see :mod:`._fast`): the emissions, the step and what the caller
    reads, in one call per update of any set of sessions (:meth:`update`), or whole
    sequences from precomputed emissions in one call (:meth:`run`)."""

    name = "numba"

    def __init__(self, params: hsmm.HSMMParams, n_sessions: int):
        if numba is None:
            raise RuntimeError("the numba engine needs numba (pip install teleseg[fast])")
        pmf = np.asarray(params.duration_pmf, dtype=float)
        tab = duration_tables(pmf)
        L, K, D = pmf.shape
        self.shape = (L, K, D)
        lk = L * K

        with np.errstate(divide="ignore"):
            logp = np.log(pmf).reshape(lk, D)
        logs = tab["log_surv"].reshape(lk, D)
        self.logp = np.ascontiguousarray(logp)
        self.logs = np.ascontiguousarray(logs)
        self.inv_s1 = np.exp(-logs[:, 0])
        pos = pmf.reshape(lk, D) > 0
        has = pos.any(-1)
        self.e_lo = np.where(has, pos.argmax(-1) + 1, D + 1).astype(np.int64)
        self.e_hi = np.where(has, D - pos[:, ::-1].argmax(-1), 0).astype(np.int64)
        # each state's ring holds the start samples of the segments that can still go on
        # (elapsed 1..e_hi: the duration pmf's exact support, nothing cut), its tables the
        # same elapsed durations, reversed and twice (see _fast), flat over the states
        self.R = np.maximum(self.e_hi, 1).astype(np.int64)
        self.roff = np.concatenate([[0], np.cumsum(self.R)[:-1]]).astype(np.int64)
        self.ring_size = int(self.R.sum())
        # scaled by a power of two, exactly (see _fast.SC); the survival from its logarithm
        # (no subnormal on the way)
        surv = np.exp(logs + _fast.LOG_SC)
        # and the same by 2^600, for sums of terms far below the normal range (see _fast)
        surv_h = np.exp(logs + _fast.LOG_SCH)
        tabs = [np.empty(2 * self.ring_size) for _ in range(4)]
        self.p2, self.s2, self.p2h, self.s2h = tabs
        for j in range(lk):
            r, o = int(self.R[j]), 2 * int(self.roff[j])
            pj = pmf.reshape(lk, D)[j]
            for dst, a in zip(tabs, (pj * _fast.SC, surv[j], pj * _fast.SCH, surv_h[j]),
                              strict=True):
                rev = a[:r][::-1]
                dst[o:o + r] = rev
                dst[o + r:o + 2 * r] = rev
        with np.errstate(divide="ignore"):
            self.log_pi = np.log(np.asarray(params.initial_probs, dtype=float)).reshape(lk)
            A = np.asarray(params.transition_matrix, dtype=float)  # (L, K, K)
        # predecessors of every state, as (state, A, log A) lists padded to the most any has
        n_pred = (A > 0).sum(-2)  # (L, K) entries into state j
        P = max(int(n_pred.max()), 1)
        self.pred = np.full((lk, P), -1, dtype=np.int64)
        self.pred_a = np.zeros((lk, P))
        for l in range(L):
            for j in range(K):
                src = np.flatnonzero(A[l, :, j] > 0)
                self.pred[l * K + j, :len(src)] = l * K + src
                self.pred_a[l * K + j, :len(src)] = A[l, src, j]
        with np.errstate(divide="ignore"):
            self.pred_w = np.log(self.pred_a)
        # everything in one float and one integer buffer (_fast.F_PARTS, I_PARTS), the
        # attributes views of them: a compiled call costs per array argument
        self.n = n = int(n_sessions)
        nf = params.means.shape[-1]
        fs, ints = self._state_fields()
        f_sizes = (sum(np.size(getattr(self, f)) for f in _fast.FT_FIELDS),
                   nf * nf * lk + nf * lk + lk + L, 1, len(_fast.SCR_FIELDS) * lk, 2 * lk,
                   n * lk, n * sum(m for _, m in fs))
        i_sizes = (_fast.N_LAY, sum(np.size(getattr(self, f)) for f in _fast.IT_FIELDS),
                   _fast.N_STATS, lk, 1, n * sum(m for _, m in ints))
        fo, io = (np.concatenate([[0], np.cumsum(z)]) for z in (f_sizes, i_sizes))
        self._F = np.zeros(fo[-1])
        self._I = np.zeros(io[-1], dtype=np.int64)
        self._lay = self._I[:_fast.N_LAY]
        self._lay[_fast._BUF:_fast._PAR] = np.concatenate([fo, io])
        self._lay[_fast._PAR:_fast._PAR + 3] = (n, L, K)
        self._lay[_fast._DIMS:_fast._DIMS + 2] = (D, P)
        self._ft = self._pack(_fast.FT_FIELDS, _fast._FT, self._F[fo[0]:fo[1]])
        self._it = self._pack(_fast.IT_FIELDS, _fast._IT, self._I[io[1]:io[2]])
        self._em = self._F[fo[1]:fo[2]]
        self._scr = self._F[fo[3]:fo[4]]
        self._ll = self._F[fo[5]:fo[6]].reshape(n, lk)
        self.stats = self._I[io[2]:io[3]]  # counts of the kernel's paths (diagnostics)
        self._alloc(n, self._F[fo[6]:], self._I[io[5]:])

    def _pack(self, fields, at, flat):
        """The attributes ``fields`` copied into ``flat`` (as long as they are together),
        and views of it from then on; their offsets into ``self._lay[at:]``."""
        parts = [np.asarray(getattr(self, f), dtype=flat.dtype) for f in fields]
        off = np.concatenate([[0], np.cumsum([a.size for a in parts])])
        assert off[-1] == flat.size
        self._lay[at:at + len(off)] = off
        for f, a, o in zip(fields, parts, off, strict=False):
            flat[o:o + a.size] = a.ravel()
            setattr(self, f, flat[o:o + a.size].reshape(a.shape))
        return flat

    def _state_fields(self):
        """A session's float state (``_fast.FS_FIELDS``) and integer state
        (``_fast.IS_FIELDS``): (name, length) each."""
        L, K, _ = self.shape
        lk = L * K
        fs = (("W", self.ring_size), ("G", lk), ("M", lk), ("meta", 4 * lk), ("probs", lk),
              ("loglik", L))
        ints = (("lo", lk), ("hi", lk), ("cur", lk), ("t", 1))
        assert tuple(f for f, _ in fs) == _fast.FS_FIELDS
        assert tuple(f for f, _ in ints) == _fast.IS_FIELDS
        return fs, ints

    def _alloc(self, n, fbuf, ibuf):
        """Every session's state: a row of one float array (``fbuf``'s start) and of one
        integer array (``ibuf``'s), the fields of :meth:`_state_fields`; the attributes are
        (strided) views of them."""
        L, K, D = self.shape
        lk = L * K
        fs, ints = self._state_fields()
        for fields, at, buf, name in ((fs, _fast._FS, fbuf, "_fs"), (ints, _fast._IS, ibuf, "_is")):
            off = np.concatenate([[0], np.cumsum([m for _, m in fields])])
            self._lay[at:at + len(off)] = off
            arr = buf[:n * off[-1]].reshape(n, off[-1])
            setattr(self, name, arr)
            for (f, m), o in zip(fields, off, strict=False):
                setattr(self, f, arr[:, o:o + m])
        self.t = self._is[:, off[-2]]
        self.meta = self.meta.reshape(n, lk, 4)
        self.probs = self.probs.reshape(n, L, K)
        for v in (self.meta, self.probs, self.t):
            assert np.shares_memory(v, self._fs) or np.shares_memory(v, self._is)
        self.lo[:] = 1
        self.G[:] = -np.inf

    def reset(self, idx) -> None:
        # emptying the bands clears it (the kernel zeroes a letter's rings at its first
        # sample, which the whole-ring sums rely on)
        self.lo[idx] = 1
        self.hi[idx] = 0
        self.G[idx] = -np.inf
        self.M[idx] = 0.0
        self.loglik[idx] = 0.0
        self.probs[idx] = 0.0
        self.t[idx] = 0

    def pack_emission(self, emission: tuple, log_prior: np.ndarray, uniform: bool) -> None:
        """The emission parameters ``(WT, WmuT, const, gaussian, t_power)`` (see
        ``_fast.emissions``), the log prior over letters and whether it is uniform (the
        posterior then does without it), into the engine's buffers, for :meth:`update`."""
        parts = [np.asarray(a, dtype=float) for a in (*emission[:3], log_prior)]
        off = np.concatenate([[0], np.cumsum([a.size for a in parts])])
        if off[-1] != self._em.size:
            raise ValueError(f"emission parameters of {off[-1]} numbers, the engine's models "
                             f"take {self._em.size}")
        self._lay[_fast._EM:_fast._EM + len(off)] = off
        self._lay[_fast._DIMS + 2] = parts[0].shape[0]  # D features
        for a, o in zip(parts, off, strict=False):
            self._em[o:o + a.size] = a.ravel()
        self._F[self._lay[_fast._BUF + 2]] = emission[4]  # t_power (PAR)
        self._lay[_fast._PAR + 3:_fast._PAR + 5] = (bool(emission[3]), bool(uniform))

    def update(self, x: np.ndarray, idx: np.ndarray, temperature: float):
        """Emissions and one step for sessions ``idx`` (``x`` (len(idx), D), C-contiguous),
        with the emissions of :meth:`pack_emission`; None if an emission is not finite
        (nothing changed), else (posterior, log-likelihoods, top, states) of those sessions
        (fresh arrays)."""
        m = idx.shape[0]
        L = self.shape[0]
        f = np.empty((2, m, L))
        i = np.empty((m, L + 1), dtype=np.int64)
        ok = _fast.update(x, idx, self._F, self._I, temperature, f, i)
        return (f[0], f[1], i[:, 0], i[:, 1:]) if ok else None

    def stepper(self, make, rows: int = 64):
        """The Remote's call, :meth:`update` of session 0 alone, as a function
        ``step(x, temperature)`` of its sample ``x``: ``make((posterior, log-likelihoods,
        top, states))`` (``make`` a tuple type; without the batch axis), or 0 if an emission
        is not finite, 3 if ``x`` is not a writeable C-contiguous float64 vector of D
        features (the type :meth:`warm` compiled the kernel for; the kernel checks D),
        nothing changed then. Everything it uses is bound once.

        The outputs are views of a row of output arrays allocated ``rows`` updates at a time
        (one allocation instead of two per update); a row is never written again, so what a
        caller keeps stays valid (and keeps its block of ``rows`` alive)."""
        kernel, F, I = _fast.update_one, self._F, self._I
        L = self.shape[0]
        nf, ni = 2 * L, L + 1
        empty, i64, new, nd, f8 = np.empty, np.int64, tuple.__new__, np.ndarray, np.dtype(float)
        end = rows * nf
        o = end  # row k of the block: f[o:o + 2L], i[u:u + L + 1], o = 2L k, u = (L + 1) k
        u = 0
        f = i = None

        def step(x, temperature):
            nonlocal o, u, f, i
            if x.__class__ is not nd or x.dtype is not f8 or x.ndim != 1:
                return 3
            flags = x.flags
            if not (flags.c_contiguous and flags.writeable):
                return 3
            if o == end:  # a new block: the old one lives on in what callers kept
                f = empty(end)
                i = empty(rows * ni, i64)
                o = u = 0
            ok = kernel(x, F, I, temperature, f, i, o)
            if ok == 1:
                a, b = o + L, u + 1
                o += nf
                u = b + L
                return new(make, (f[a - L:a], f[a:o], i[b - 1], i[b:u]))
            return ok

        return step

    def run(self, log_likelihoods: np.ndarray, want_state: bool = True):
        """Whole sequences from their first sample: ``log_likelihoods`` (n, T, L·K) emission
        log-densities, one sequence per session 0..n-1; returns the prefix log-likelihoods
        (n, T, L) and every letter's most likely state (n, T, L) (None unless
        ``want_state``). The sessions' state is the last sample's afterwards."""
        LL = np.ascontiguousarray(log_likelihoods, dtype=float)
        n, T, _ = LL.shape
        if n > self.n:
            raise ValueError(f"{n} sequences for an engine of {self.n} sessions")
        L, K, _ = self.shape
        out_ll = np.empty((n, T, L))
        out_state = np.empty((n, T, L) if want_state else (0, 0, 0), dtype=np.int64)
        self.reset(np.arange(n))  # sessions 0..n-1
        _fast.run(LL, L, K, self._fs, self._is, self._ft, self._it, self._scr, self._lay,
                  out_ll, out_state, want_state, self.stats)
        return out_ll, (out_state if want_state else None)

    def warm(self, n_features: int, one: bool = False) -> None:
        """Compile, or load from numba's cache, the kernel now, not at the first sample of a
        stream: one update of session 0, undone (after :meth:`pack_emission`), by
        :meth:`stepper`'s kernel if ``one`` (a single session's filter uses no other), else
        by :meth:`update`'s."""
        if self.n:
            idx = np.zeros(1, dtype=np.int64)
            if one:
                self.stepper(tuple, rows=1)(np.zeros(n_features), 1.0)
            else:
                self.update(np.zeros((1, n_features)), idx, 1.0)
            self.reset(idx)
            self.stats[:] = 0

    @property
    def log_beta(self) -> np.ndarray:
        """(n, L, K, Dmax) log β normalized per letter, index ``e - 1`` (for alpha())."""
        L, K, D = self.shape
        out = np.empty((self.n, L * K, D))
        _fast.log_beta(self.W, self.lo, self.hi, self.G, self.t, self.logs, self.e_hi, self.R,
                       self.roff, L, K, out)
        return out.reshape(self.n, L, K, D)
