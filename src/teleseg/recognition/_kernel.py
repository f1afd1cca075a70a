"""Compiled kernels of :class:`teleseg.recognition.engine.NumbaEngine` (needs numba).

State of one session, per state ``j = l * K + k`` of every letter, by the sample ``s`` at which
a segment started (slot ``s % Dmax``; counting up moves nothing):

* ``lin[j, slot]``: the entry, a probability relative to ``exp(scale[j])``, if at least
  ``TINY``; the start samples ``lb0[j]..lb1[j]`` hold them (0: none);
* ``side[j, slot]``: an entry below ``TINY``, as ``u = log(entry) - log S(e)``: its value
  after ``e`` samples is ``u + log S(e)``, so it needs no work while the segment goes on;
  start samples ``sb0[j]..sb1[j]`` (-inf: none).

Nothing outside a band is ever read, so a reset empties the bands and clears nothing. The
linear entries of a band are updated in one branch-free loop (the hazard tables are stored
reversed and twice, so that a band's slots index them contiguously); entries that fall
below ``TINY`` are flagged in it and moved to ``side`` after.
"""

from __future__ import annotations

import math

import numpy as np

try:  # the ``fast`` extra; without it this module only holds the constants
    import numba
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

    def njit(*args, **kwargs):
        return lambda f: f

# The constants live here, not in engine.py: numba's cache (cache=True) is keyed on this
# file, and a compiled kernel keeps the values it was compiled with.
TINY = 1e-300
"""An entry below this (relative to its state's scale) is stored as its logarithm."""
LOG_TINY = float(np.log(TINY))
RENORM_LO, RENORM_HI = 1e-200, 1e100
"""A state whose mass (relative to its scale) leaves this range is rescaled; inside it the
logarithmic entries (each below TINY) are negligible in the state's mass (below 1e-197)."""
SUM_SAFE = 1e-284
"""What ends from a state is summed over its linear entries alone when that sum is at least
``SUM_SAFE`` times (its mass + its logarithmic entries + 1): the terms left out (each below
``TINY`` or below ``TINY`` times an entry) are then below 1e-16 of it."""

NEG_INF = -np.inf
LOG_RENORM_HI = math.log(RENORM_HI)
W_MIN = 1e-290
"""A state weight exp(scale) below this is not used for ratios (logs are)."""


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
def emissions(X, W, Wmu, const, gaussian, t_power, out):
    """Emission log-densities ``out[q, j]`` of samples ``X[q]`` (whitened distance through the
    lower-triangular ``W`` (L·K, D, D) and ``Wmu`` (L·K, D)); False if any is not finite."""
    m, D = X.shape
    LK = const.shape[0]
    ok = True
    for q in range(m):
        for j in range(LK):
            s = 0.0
            for a in range(D):
                y = -Wmu[j, a]
                for b in range(a + 1):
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


@njit(cache=True, inline="always")
def _slot(s, t, tm, D):
    """``s % D`` for a start sample ``t - D <= s <= t`` (``tm = t % D``): no division."""
    r = tm - (t - s)
    return r + D if r < 0 else r


@njit(cache=True, inline="always")
def _fill(a, j, s0, s1, D, value):
    """``a[j, s % D] = value`` for start samples ``s0 <= s < s1`` (fewer than D of them)."""
    r = s0 % D
    for _ in range(s1 - s0):
        a[j, r] = value
        r += 1
        if r == D:
            r = 0


@njit(cache=True, inline="always")
def _extend_side(side, j, sb0, sb1, s, D):
    if sb1 < sb0:
        return s, s
    if s < sb0:
        if sb0 - s > 1:
            _fill(side, j, s + 1, sb0, D, NEG_INF)
        return s, sb1
    if s > sb1:
        if s - sb1 > 1:
            _fill(side, j, sb1 + 1, s, D, NEG_INF)
        return sb0, s
    return sb0, sb1


@njit(cache=True, inline="always")
def _lse_add(m, acc, v):
    """One more term ``v`` of a running log-sum-exp kept as (max, sum relative to it)."""
    if v == NEG_INF:
        return m, acc
    if v > m:
        return v, acc * math.exp(m - v) + 1.0
    return m, acc + math.exp(v - m)


@njit(cache=True)
def _log_ended(lin, side, j, so, lb0, lb1, sb0, sb1, t, D, log_go, log_end, log_surv):
    """log Σ_e x_e p(e) / S(e) over every entry as it was before this step's count-up
    (linear entries hold ``x S(e+1) / S(e)`` now), in log space; ``e = t - s``."""
    m = NEG_INF
    acc = 0.0
    for s in range(lb0, lb1 + 1):
        x = lin[j, s % D]
        if x > 0.0:
            e = t - s
            m, acc = _lse_add(m, acc, math.log(x) - log_go[j, e - 1] + log_end[j, e - 1])
    for s in range(max(sb0, t - D), sb1 + 1):
        u = side[j, s % D]
        e = t - s
        if u > NEG_INF and e >= 1:
            m, acc = _lse_add(m, acc, u + so + log_surv[j, e - 1] + log_end[j, e - 1])
    return m + math.log(acc) if m > NEG_INF else NEG_INF


@njit(cache=True)
def _rebase(lin, side, j, so, lb0, lb1, sb0, sb1, t, D, log_surv, shift_in, vals):
    """Every entry relative to ``scale + shift``, re-sorted into linear and logarithmic
    (``shift_in`` NaN: the log of the total, so that the state's mass is 1), the logarithmic
    ones rewritten with side offset 0. Entries have elapsed ``e = t - s + 1``. Returns
    (shift, mass, lb0, lb1, sb0, sb1)."""
    lo = lb0 if lb1 >= lb0 else sb0
    hi = lb1 if lb1 >= lb0 else sb1
    if sb1 >= sb0:
        lo = min(lo, sb0)
        hi = max(hi, sb1)
    lo = max(lo, t - D + 1)
    shift = shift_in
    if shift != shift:  # the log of the total
        m = NEG_INF
        for s in range(lo, hi + 1):
            v = _entry_log(lin, side, j, so, lb0, lb1, sb0, sb1, s, t, D, log_surv)
            if v > m:
                m = v
        if m == NEG_INF:
            return NEG_INF, 0.0, 1, 0, 1, 0
        acc = 0.0
        for s in range(lo, hi + 1):
            v = _entry_log(lin, side, j, so, lb0, lb1, sb0, sb1, s, t, D, log_surv)
            if v > NEG_INF:
                acc += math.exp(v - m)
        shift = m + math.log(acc)
    # values first (the two arrays are rewritten over lo..hi, so read all before writing)
    n = hi - lo + 1
    for i in range(n):
        vals[i] = _entry_log(lin, side, j, so, lb0, lb1, sb0, sb1, lo + i, t, D, log_surv) - shift
    mass = 0.0
    nl0, nl1, ns0, ns1 = 1, 0, 1, 0
    for i in range(n):
        s = lo + i
        slot = s % D
        v = vals[i]
        if v >= LOG_TINY:
            x = math.exp(v)
            lin[j, slot] = x
            side[j, slot] = NEG_INF
            mass += x
            if nl1 < nl0:
                nl0 = s
            nl1 = s
        else:
            lin[j, slot] = 0.0
            if v > NEG_INF:
                side[j, slot] = v - log_surv[j, t - s]
                if ns1 < ns0:
                    ns0 = s
                ns1 = s
            else:
                side[j, slot] = NEG_INF
    return shift, mass, nl0, nl1, ns0, ns1


@njit(cache=True)
def _shift_down(lin, side, j, so_new, lb0, lb1, sb0, sb1, t, D, log_surv, d):
    """The linear entries relative to ``scale + d`` (d > 0; the logarithmic ones follow
    through their offset, ``so_new``): multiplied by exp(-d), those below TINY moved to the
    logarithmic side. Entries have elapsed ``e = t - s + 1``. Returns (mass, bands)."""
    f = math.exp(-d)
    mass = 0.0
    for s in range(lb0, lb1 + 1):
        slot = s % D
        x = lin[j, slot]
        if x == 0.0:
            continue
        v = x * f
        if v >= TINY:
            lin[j, slot] = v
            mass += v
        else:
            lin[j, slot] = 0.0
            sb0, sb1 = _extend_side(side, j, sb0, sb1, s, D)
            side[j, slot] = math.log(x) - d - log_surv[j, t - s] - so_new
    while lb0 <= lb1 and lin[j, lb0 % D] == 0.0:
        lb0 += 1
    while lb1 >= lb0 and lin[j, lb1 % D] == 0.0:
        lb1 -= 1
    return mass, lb0, lb1, sb0, sb1


@njit(cache=True, inline="always")
def _entry_log(lin, side, j, so, lb0, lb1, sb0, sb1, s, t, D, log_surv):
    """log of the entry that started at ``s`` (elapsed ``t - s + 1``), relative to the scale."""
    slot = s % D
    if lb0 <= s <= lb1:
        x = lin[j, slot]
        if x > 0.0:
            return math.log(x)
    if sb0 <= s <= sb1:
        u = side[j, slot]
        if u > NEG_INF:
            return u + so + log_surv[j, t - s]
    return NEG_INF


@njit(cache=True)
def update(X, idx, L, K, W, Wmu, const, gaussian, t_power, lin, side, soff, band, scale, weight,
           mass, loglik, probs, tcount, go2, end2, log_go, log_end, log_surv, log_pi, pred,
           pred_w, pred_a, temperature, log_prior, uniform, ll, ended, elog, in_acc, in_log, tmp,
           out_post, out_ll, out_top, out_state, stats):
    """Emissions of samples ``X[q]`` and one step of sessions ``idx[q]``; returns False
    (nothing changed) if an emission is not finite. Writes the posterior over letters, the
    log-likelihoods, the top letter and every letter's most likely state into ``out_*``."""
    if not emissions(X, W, Wmu, const, gaussian, t_power, ll):
        return False
    D = lin.shape[2]
    P = pred.shape[1]
    for q in range(idx.shape[0]):
        n = idx[q]
        t = tcount[n]  # index of this sample; the entries are as they were after t - 1
        LIN = lin[n]
        SIDE = side[n]
        B = band[n]  # (L*K, 4): lb0, lb1, sb0, sb1
        sg = scale[n]
        SO = soff[n]
        Wt = weight[n]
        M = mass[n]
        tm = t % D
        off = D - 1 - (tm - 1 if tm > 0 else D - 1)  # go2[j, slot + off] = go[j, e - 1]
        for l in range(L):
            base = l * K
            if t > 0 and loglik[n, l] == NEG_INF:
                continue  # a dead letter stays dead
            if t == 0:
                for k in range(K):
                    j = base + k
                    B[j, 2] = 1
                    B[j, 3] = 0
                    SO[j] = 0.0
                    if log_pi[j] > NEG_INF:
                        sg[j] = log_pi[j]
                        LIN[j, 0] = 1.0
                        M[j] = 1.0
                        B[j, 0] = 0
                        B[j, 1] = 0
                    else:
                        sg[j] = NEG_INF
                        M[j] = 0.0
                        B[j, 0] = 1
                        B[j, 1] = 0
            else:
                # every segment goes on or ends
                for k in range(K):
                    j = base + k
                    lb0, lb1, sb0, sb1 = B[j, 0], B[j, 1], B[j, 2], B[j, 3]
                    if sb0 < t - D:  # logarithmic entries past Dmax are gone
                        sb0 = t - D
                    if lb1 < lb0 and sb1 < sb0:
                        ended[j] = 0.0
                        elog[j] = NEG_INF
                        M[j] = 0.0
                        B[j, 0], B[j, 1], B[j, 2], B[j, 3] = 1, 0, 1, 0
                    else:
                        m_prev = M[j]
                        elin = 0.0
                        mlin = 0.0
                        bad = 0.0
                        fin = 0.0  # entries that ended for sure (hazard 1), gone from the arrays
                        if lb1 >= lb0:
                            s0 = _slot(lb0, t, tm, D)
                            n1 = min(lb1 - lb0 + 1, D - s0)
                            for run in range(2):
                                a0 = s0 if run == 0 else 0
                                a1 = s0 + n1 if run == 0 else lb1 - lb0 + 1 - n1
                                if a1 > a0:
                                    for slot in range(a0, a1):  # (written out: no views)
                                        x = LIN[j, slot]
                                        v = x * go2[j, slot + off]
                                        elin += x * end2[j, slot + off]
                                        ok = v >= TINY
                                        LIN[j, slot] = v if ok else -x
                                        mlin += v if ok else 0.0
                                        bad += 0.0 if ok else x
                            if bad > 0.0:  # entries that fell below TINY: to the logarithmic side
                                stats[2] += 1
                                for run in range(2):
                                    a0 = s0 if run == 0 else 0
                                    a1 = s0 + n1 if run == 0 else lb1 - lb0 + 1 - n1
                                    sbase = lb0 - s0 if run == 0 else lb0 + n1
                                    for slot in range(a0, a1):
                                        x = -LIN[j, slot]
                                        if x > 0.0:
                                            LIN[j, slot] = 0.0
                                            s = sbase + slot
                                            e = t - s
                                            lg = log_go[j, e - 1]
                                            if lg == NEG_INF:
                                                fin += x
                                            else:
                                                if sb1 < sb0:
                                                    sb0 = s
                                                    sb1 = s
                                                elif s > sb1:
                                                    r = _slot(sb1 + 1, t, tm, D)
                                                    for _ in range(s - sb1 - 1):
                                                        SIDE[j, r] = NEG_INF
                                                        r = r + 1 if r + 1 < D else 0
                                                    sb1 = s
                                                elif s < sb0:
                                                    r = _slot(s + 1, t, tm, D)
                                                    for _ in range(sb0 - s - 1):
                                                        SIDE[j, r] = NEG_INF
                                                        r = r + 1 if r + 1 < D else 0
                                                    sb0 = s
                                                SIDE[j, slot] = math.log(x) - log_surv[j, e - 1] \
                                                    - SO[j]
                        while lb0 <= lb1 and LIN[j, _slot(lb0, t, tm, D)] == 0.0:
                            lb0 += 1
                        while lb1 >= lb0 and LIN[j, _slot(lb1, t, tm, D)] == 0.0:
                            lb1 -= 1
                        nside = sb1 - sb0 + 1 if sb1 >= sb0 else 0
                        if elin >= SUM_SAFE * (m_prev + nside + 1.0):
                            ended[j] = elin
                            elog[j] = NEG_INF
                        else:
                            # the terms left out (logarithmic entries, hazards or products below
                            # TINY) may be all there is: every term again, in log space
                            stats[1] += 1
                            le = _log_ended(LIN, SIDE, j, SO[j], lb0, lb1, sb0, sb1, t, D, log_go,
                                            log_end, log_surv)
                            if fin > 0.0:
                                le = _logaddexp(le, math.log(fin))
                            ended[j] = 0.0
                            elog[j] = le
                        M[j] = mlin
                        if sb0 < t - D + 1:  # those at Dmax have just ended
                            sb0 = t - D + 1
                        B[j, 0], B[j, 1], B[j, 2], B[j, 3] = lb0, lb1, sb0, sb1
                # what ended enters the next states, at elapsed 1 (start sample t)
                slot = tm
                for k in range(K):  # all inflows first: they read the scales of t - 1
                    j = base + k
                    empty = (B[j, 1] < B[j, 0] and B[j, 3] < B[j, 2]) or sg[j] == NEG_INF
                    acc = 0.0  # inflow relative to exp(sg[j]), from linear ratios
                    alog = NEG_INF  # the rest, absolute, in log space
                    for p in range(P):
                        src = pred[j, p]
                        if src < 0:
                            break
                        c = 0.0
                        if ended[src] > 0.0 and not empty and Wt[src] > W_MIN and \
                                Wt[j] > W_MIN and Wt[src] < 1e250 * Wt[j]:
                            c = ended[src] * pred_a[j, p] * (Wt[src] / Wt[j])
                        if TINY <= c <= 1e250:  # a normal product: no logs needed
                            acc += c
                        else:
                            le = math.log(ended[src]) if ended[src] > 0.0 else elog[src]
                            if le > NEG_INF:
                                alog = _logaddexp(alog, sg[src] + le + pred_w[j, p])
                    in_acc[j] = acc
                    in_log[j] = alog
                for k in range(K):
                    j = base + k
                    lb0, lb1, sb0, sb1 = B[j, 0], B[j, 1], B[j, 2], B[j, 3]
                    empty = (lb1 < lb0 and sb1 < sb0) or sg[j] == NEG_INF
                    acc = in_acc[j]
                    alog = in_log[j]
                    v = 0.0  # the new entry, linear, or d: its log (relative to sg[j])
                    d = NEG_INF
                    if alog == NEG_INF:
                        if TINY <= acc <= RENORM_HI:  # the common case: no logs
                            v = acc
                        elif acc > 0.0:
                            d = math.log(acc)
                    elif empty:
                        sg[j] = alog
                        SO[j] = 0.0
                        d = 0.0
                    else:
                        d = alog - sg[j]
                        if acc > 0.0:
                            d = _logaddexp(d, math.log(acc))
                    if alog > NEG_INF:
                        stats[6] += 1
                    if d > LOG_RENORM_HI:  # the new segments outweigh the state's others
                        stats[4] += 1
                        M[j], lb0, lb1, sb0, sb1 = _shift_down(LIN, SIDE, j, SO[j] - d, lb0,
                                                               lb1, sb0, sb1, t, D, log_surv, d)
                        sg[j] += d
                        SO[j] -= d
                        d = 0.0
                    if d >= LOG_TINY:
                        v = math.exp(d)
                    if v > 0.0:
                        if lb1 < lb0:
                            lb0 = t
                        else:  # clear the slots between the band and the new entry
                            r = _slot(lb1 + 1, t, tm, D)
                            for _ in range(t - lb1 - 1):
                                LIN[j, r] = 0.0
                                r = r + 1 if r + 1 < D else 0
                        lb1 = t
                        LIN[j, slot] = v
                        M[j] += v
                    elif d > NEG_INF:
                        if sb1 < sb0:
                            sb0 = t
                        else:
                            r = _slot(sb1 + 1, t, tm, D)
                            for _ in range(t - sb1 - 1):
                                SIDE[j, r] = NEG_INF
                                r = r + 1 if r + 1 < D else 0
                        sb1 = t
                        SIDE[j, slot] = d - SO[j]  # log S(1) = 0
                    if M[j] > RENORM_HI:  # entries shrink: no logarithmic one can grow
                        sh = math.log(M[j])
                        M[j], lb0, lb1, sb0, sb1 = _shift_down(LIN, SIDE, j, SO[j] - sh, lb0,
                                                               lb1, sb0, sb1, t, D, log_surv, sh)
                        sg[j] += sh
                        SO[j] -= sh
                    elif (lb1 >= lb0 or sb1 >= sb0) and M[j] < RENORM_LO:
                        # every entry grows: logarithmic ones may come back into range
                        stats[3] += 1
                        sh, m2, lb0, lb1, sb0, sb1 = _rebase(LIN, SIDE, j, SO[j], lb0, lb1,
                                                             sb0, sb1, t, D, log_surv, np.nan,
                                                             tmp)
                        SO[j] = 0.0
                        if sh == NEG_INF:
                            sg[j] = NEG_INF
                            M[j] = 0.0
                        else:
                            sg[j] += sh
                            M[j] = m2
                    if lb1 < lb0 and sb1 < sb0:
                        sg[j] = NEG_INF
                        M[j] = 0.0
                    B[j, 0], B[j, 1], B[j, 2], B[j, 3] = lb0, lb1, sb0, sb1
            # the sample: every state's log scale moves by its emission; renormalize the letter
            smax = NEG_INF
            for k in range(K):
                j = base + k
                if sg[j] > NEG_INF:
                    sg[j] += ll[q, j]
                    if sg[j] > smax:
                        smax = sg[j]
            if smax == NEG_INF:
                loglik[n, l] = NEG_INF
                for k in range(K):
                    probs[n, base + k] = 0.0
                    Wt[base + k] = 0.0
                continue
            tot = 0.0
            for k in range(K):
                j = base + k
                if sg[j] > smax - 745.0:
                    ew = math.exp(sg[j] - smax)
                    Wt[j] = ew
                    w = ew * M[j]
                else:
                    Wt[j] = 0.0
                    w = 0.0
                probs[n, j] = w
                tot += w
            norm = smax + math.log(tot)
            for k in range(K):
                j = base + k
                probs[n, j] /= tot
                if sg[j] > NEG_INF:
                    sg[j] -= norm
                    # exp(sg): a ratio of normal numbers, or (where exp(sg - smax) has lost
                    # digits below the normal range) an exponential of its own
                    if Wt[j] >= 1e-300:
                        Wt[j] = Wt[j] / tot
                    else:
                        Wt[j] = math.exp(sg[j]) if sg[j] > -745.0 else 0.0
            loglik[n, l] += norm
        tcount[n] = t + 1
        # what the caller reads: posterior over letters, top letter, states
        best = NEG_INF
        top = 0
        for l in range(L):
            v = loglik[n, l] / temperature
            if not uniform:
                v += log_prior[l]
            out_post[q, l] = v
            out_ll[q, l] = loglik[n, l]
            if v > best:
                best = v
                top = l
        out_top[q] = top
        tot = 0.0
        for l in range(L):
            v = math.exp(out_post[q, l] - best) if best > NEG_INF else 0.0
            out_post[q, l] = v
            tot += v
        for l in range(L):
            out_post[q, l] = out_post[q, l] / tot if tot > 0.0 else 0.0
            kb = 0
            pb = -1.0
            for k in range(K):
                if probs[n, l * K + k] > pb:
                    pb = probs[n, l * K + k]
                    kb = k
            out_state[q, l] = kb
    return True


@njit(cache=True)
def log_beta(lin, side, soff, band, scale, tcount, log_surv, L, K, out):
    """``out[n, j, e - 1]`` = log β of every session's entries (normalized per letter)."""
    N = lin.shape[0]
    D = lin.shape[2]
    for n in range(N):
        t = tcount[n] - 1  # the last sample's index
        for j in range(L * K):
            for e in range(D):
                out[n, j, e] = NEG_INF
            if t < 0 or scale[n, j] == NEG_INF:
                continue
            lb0, lb1, sb0, sb1 = band[n, j, 0], band[n, j, 1], band[n, j, 2], band[n, j, 3]
            for s in range(max(min(lb0, sb0), t - D + 1), max(lb1, sb1) + 1):
                v = _entry_log(lin[n], side[n], j, soff[n, j], lb0, lb1, sb0, sb1, s, t, D,
                               log_surv)
                if v > NEG_INF:
                    out[n, j, t - s] = v + scale[n, j]
