"""Compiled kernels of :class:`teleseg.recognition.engine.NumbaEngine` (needs numba).

Entry encoding of ``ring[n, j, slot]`` (state ``j = l * K + k``, slot = the sample at which
the segment started, modulo Dmax): ``x > 0`` a probability relative to ``exp(scale[n, j])``,
``x < 0`` the logarithm of one below ``TINY`` (always below ``log TINY``, about -691),
``x == 0`` nothing. Only elapsed durations ``lo..hi`` of a state are ever read.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .engine import LOG_TINY, RENORM_HI, RENORM_LO, SUM_SAFE, TINY

NEG_INF = -np.inf
LOG_RENORM_HI = math.log(RENORM_HI)


@njit(cache=True, inline="always")
def _logaddexp(a, b):
    if a == NEG_INF:
        return b
    if b == NEG_INF:
        return a
    if a > b:
        return a + math.log1p(math.exp(b - a))
    return b + math.log1p(math.exp(a - b))


@njit(cache=True)
def _log_total(row, lo, hi, t, D):
    """log Σ of a state's entries (linear and logarithmic), relative to its scale."""
    m = NEG_INF
    for e in range(lo, hi + 1):
        x = row[(t - e + 1) % D]
        if x != 0.0:
            v = math.log(x) if x > 0.0 else x
            if v > m:
                m = v
    if m == NEG_INF:
        return m
    s = 0.0
    for e in range(lo, hi + 1):
        x = row[(t - e + 1) % D]
        if x != 0.0:
            v = math.log(x) if x > 0.0 else x
            s += math.exp(v - m)
    return m + math.log(s)


@njit(cache=True)
def _log_ended(row, lo, hi, t, D, log_go, log_end):
    """log Σ_e x_e p(e) / S(e) over the entries that have just gone on from e to e + 1
    (their values ``x' = x_e S(e+1) / S(e)`` at elapsed ``lo..hi``), in log space."""
    m = NEG_INF
    for e1 in range(lo, hi + 1):
        x = row[(t - e1 + 1) % D]
        if x != 0.0:
            v = (math.log(x) if x > 0.0 else x) - log_go[e1 - 2] + log_end[e1 - 2]
            if v > m:
                m = v
    if m == NEG_INF:
        return m
    s = 0.0
    for e1 in range(lo, hi + 1):
        x = row[(t - e1 + 1) % D]
        if x != 0.0:
            v = (math.log(x) if x > 0.0 else x) - log_go[e1 - 2] + log_end[e1 - 2]
            s += math.exp(v - m)
    return m + math.log(s)


@njit(cache=True)
def _rebase(row, lo, hi, t, D, shift):
    """Entries relative to ``scale + shift``; returns (linear mass, lo, hi)."""
    mass = 0.0
    nlo = D + 1
    nhi = 0
    for e in range(lo, hi + 1):
        slot = (t - e + 1) % D
        x = row[slot]
        if x == 0.0:
            continue
        lv = (math.log(x) if x > 0.0 else x) - shift
        if lv >= LOG_TINY:
            v = math.exp(lv)
            row[slot] = v
            mass += v
        elif lv == NEG_INF:
            row[slot] = 0.0
            continue
        else:
            row[slot] = lv
        if e < nlo:
            nlo = e
        if e > nhi:
            nhi = e
    return mass, nlo, nhi


@njit(cache=True)
def emissions(X, W, Wmu, const, gaussian, t_power, out):
    """Emission log-densities ``out[q, j]`` of samples ``X[q]`` (whitened distance through
    ``W`` (L·K, D, D) and ``Wmu`` (L·K, D)); False if any is not finite."""
    m, D = X.shape
    LK = const.shape[0]
    ok = True
    for q in range(m):
        for j in range(LK):
            s = 0.0
            for a in range(D):
                y = -Wmu[j, a]
                for b in range(D):
                    y += W[j, a, b] * X[q, b]
                s += y * y
            if gaussian:
                v = const[j] - s
            else:
                v = const[j] + t_power * math.log1p(s)
            out[q, j] = v
            if not (v > NEG_INF and v < np.inf):
                ok = False
    return ok


@njit(cache=True)
def steps(ll, idx, L, K, ring, scale, mass, lo, hi, loglik, probs, tcount, go, end, log_go,
          log_end, log_pi, pred, pred_w, ended, inflow):
    """One sample for each session ``idx[q]``, its emission log-densities ``ll[q]`` (L·K)."""
    D = ring.shape[2]
    P = pred.shape[1]
    for q in range(idx.shape[0]):
        n = idx[q]
        t = tcount[n]  # index of this sample; the entries are as they were after t - 1
        R = ring[n]
        sg = scale[n]
        M = mass[n]
        LO = lo[n]
        HI = hi[n]
        for l in range(L):
            base = l * K
            if t > 0 and loglik[n, l] == NEG_INF:
                continue  # a dead letter stays dead
            if t == 0:
                for k in range(K):
                    j = base + k
                    LO[j] = 1
                    if log_pi[j] > NEG_INF:
                        sg[j] = log_pi[j]
                        R[j, 0] = 1.0
                        M[j] = 1.0
                        HI[j] = 1
                    else:
                        sg[j] = NEG_INF
                        M[j] = 0.0
                        HI[j] = 0
            else:
                # every segment goes on or ends
                for k in range(K):
                    j = base + k
                    if HI[j] == 0:
                        ended[j] = NEG_INF
                        continue
                    elin = 0.0  # what ends, over the linear entries (terms below TINY: 0)
                    fin_lin = 0.0  # entries that end for sure (hazard 1), linear and log
                    fin_log = NEG_INF
                    mlin = 0.0
                    nlo = D + 1
                    nhi = 0
                    for e in range(LO[j], HI[j] + 1):
                        slot = (t - e) % D  # started at sample t - e
                        x = R[j, slot]
                        if x == 0.0:
                            continue
                        lg = log_go[j, e - 1]
                        if x > 0.0:
                            elin += x * end[j, e - 1]
                            if lg == NEG_INF:
                                fin_lin += x
                                R[j, slot] = 0.0
                                continue
                            v = x * go[j, e - 1]
                            if v >= TINY:
                                R[j, slot] = v
                                mlin += v
                            else:
                                R[j, slot] = math.log(x) + lg
                        else:
                            if lg == NEG_INF:
                                fin_log = _logaddexp(fin_log, x)
                                R[j, slot] = 0.0
                                continue
                            R[j, slot] = x + lg
                        if e + 1 < nlo:
                            nlo = e + 1
                        nhi = e + 1
                    if elin >= SUM_SAFE:
                        lend = math.log(elin)
                    else:
                        # the terms left out (logarithmic entries, hazards or products below
                        # TINY) may be all there is: every term again, in log space, the
                        # entries that went on from their new values (x = x' / go)
                        lend = _log_ended(R[j], nlo, nhi, t, D, log_go[j], log_end[j])
                        if fin_lin > 0.0:
                            lend = _logaddexp(lend, math.log(fin_lin))
                        lend = _logaddexp(lend, fin_log)
                    ended[j] = sg[j] + lend if lend > NEG_INF else NEG_INF
                    M[j] = mlin
                    if nhi == 0:
                        LO[j] = 1
                        HI[j] = 0
                        sg[j] = NEG_INF
                        M[j] = 0.0
                    else:
                        LO[j] = nlo
                        HI[j] = nhi
                # what ended enters the next states
                for k in range(K):
                    j = base + k
                    li = NEG_INF
                    for p in range(P):
                        src = pred[j, p]
                        if src < 0:
                            break
                        li = _logaddexp(li, ended[src] + pred_w[j, p])
                    inflow[j] = li
                slot = t % D  # the segments that start now
                for k in range(K):
                    j = base + k
                    li = inflow[j]
                    if li > NEG_INF:
                        if HI[j] == 0:
                            sg[j] = li
                            R[j, slot] = 1.0
                            M[j] = 1.0
                            LO[j] = 1
                            HI[j] = 1
                            continue
                        d = li - sg[j]
                        if d > LOG_RENORM_HI:  # the new segments outweigh the state's others
                            m2, a, b = _rebase(R[j], LO[j], HI[j], t, D, d)
                            sg[j] = li
                            R[j, slot] = 1.0
                            M[j] = m2 + 1.0
                            HI[j] = max(b, 1)
                        elif d >= LOG_TINY:
                            v = math.exp(d)
                            R[j, slot] = v
                            M[j] += v
                        else:
                            R[j, slot] = d
                        LO[j] = 1
                    if HI[j] > 0 and not (RENORM_LO <= M[j] <= RENORM_HI):
                        if M[j] >= SUM_SAFE:
                            shift = math.log(M[j])
                        else:
                            shift = _log_total(R[j], LO[j], HI[j], t, D)
                        if shift == NEG_INF:
                            LO[j] = 1
                            HI[j] = 0
                            sg[j] = NEG_INF
                            M[j] = 0.0
                        else:
                            m2, a, b = _rebase(R[j], LO[j], HI[j], t, D, shift)
                            sg[j] += shift
                            M[j] = m2
                            LO[j] = a
                            HI[j] = b
            # the sample: every state's log scale moves by its emission; renormalize the letter
            smax = NEG_INF
            for k in range(K):
                j = base + k
                if HI[j] > 0:
                    sg[j] += ll[q, j]
                    if sg[j] > smax:
                        smax = sg[j]
            if smax == NEG_INF:
                loglik[n, l] = NEG_INF
                for k in range(K):
                    probs[n, base + k] = 0.0
                continue
            tot = 0.0
            for k in range(K):
                j = base + k
                w = math.exp(sg[j] - smax) * M[j] if HI[j] > 0 else 0.0
                probs[n, j] = w
                tot += w
            norm = smax + math.log(tot)
            for k in range(K):
                j = base + k
                probs[n, j] /= tot
                if HI[j] > 0:
                    sg[j] -= norm
            loglik[n, l] += norm
        tcount[n] = t + 1
