"""Compiled kernels of :class:`teleseg.recognition.engine.NumbaEngine` (needs numba).

The state, by start sample
--------------------------
A segment of state ``j`` that started at sample ``s`` holds, after sample ``t``,
``β = exp(G[j]) · w_s · S_j(t - s + 1)``: the state's log scale ``G[j]`` (every emission of
the state is added to it; it is renormalized per letter), the segment's weight ``w_s``, fixed
when the segment starts, and the survival ``S(e) = P(d >= e)`` of the elapsed duration, a
table. Counting up changes nothing stored. One step of a state is then two dot products of
its weights with two tables: what ends, ``Σ_s w_s p(t - s)``, and what goes on (its mass),
``Σ_s w_s S(t - s + 1)``. The weights of a state are a ring over its start samples
``lo[j]..hi[j]``, as long as the longest duration its pmf can give (``R[j] = e_hi[j]``: the
exact support, nothing cut; at durations x1/32 on 2Dletters 39 slots on average instead of
``Dmax`` = 110), all rings of a session one flat array (``W[n, roff[j] + s % R[j]]``); the
slot of the current sample is counted, not divided (``cur``). The tables are stored over the
same support, reversed and twice (``p2[2 roff[j] + s % R[j] + off]``), so the dot products
run over contiguous memory. Outside its band a ring holds zeros (cleared at a letter's first
sample, a slot as its segment leaves), so where the band fills most of the ring both sums
take the whole ring in one pass instead of two around the wrap.

Nothing is dropped
------------------
A weight is a plain double relative to ``exp(G[j])`` when within ``[TINY, WMAX]``, else its
logarithm ``lg``, stored as ``lg - BIG`` (a negative number) in the same ring: linear weights
are positive, zero is empty. The dot products use the linear weights alone when the terms
they leave out (the logarithmic weights, at most ``nside[j] · exp(side_hi[j])``, and what
the products' rounding below the normal range may lose, ``5e-324 · (1 + wmax[j])`` each)
are below ``1e-17`` of the sum: then the sum is exact to double precision. Otherwise
(:func:`_exact_sum`) the logarithmic weights are summed in log space on their own, and the
linear ones by the same dot product where that alone is exact, else, when all its terms are
tiny, by the dot product with the tables scaled by 2^600 (where products far below the
normal range are normal numbers), and only where that is not exact either term by term in
log space. When a state's mass leaves ``[RENORM_LO, RENORM_HI]`` its scale moves and its
weights are rewritten (logarithmic ones that come back into range become linear again), so
the linear weights carry the mass and the slow paths stay rare.

What it costs
-------------
About 110 ns per state and sample (26 letters of 10 states: 28 µs in :func:`run`; the
whole-ring pass made it 1.07-1.10x faster). Where a cheap bound settles a test, the costly
form is not computed: the logarithmic weights' share of a bound without ``exp`` while they
are all below ``exp(-690)`` (:func:`_side_ub`), no ``exp`` whose result is 0 or too small
to change a sum (:func:`_lae`, :func:`_acc`, ``LOG_DROWNED``), and the bounds never touch a
subnormal number (the product ``n · SUB`` was the step's hottest instruction; computing the
bounds in normal numbers took 5 µs off 35).

The same numbers as the log-space oracle of :mod:`teleseg.models.hsmm` at any tempo and
duration sharpness (tested), for many sessions at once, one call per update (or per whole
sequence, :func:`run`).
"""

from __future__ import annotations

import math

import numpy as np

try:  # the ``fast`` extra; without it this module only holds the constants
    import numba
    from numba import njit, uint64
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None
    uint64 = int

    def njit(*args, **kwargs):
        return lambda f: f

# The constants live here: numba's cache (cache=True) is keyed on this file, and a compiled
# kernel keeps the values it was compiled with.
TINY = 1e-300
"""A weight below this (relative to its state's scale) is stored as its logarithm."""
LOG_TINY = float(np.log(TINY))
RENORM_LO, RENORM_HI = 1e-200, 1e100
"""A state whose mass (relative to its scale) leaves this range is rescaled."""
SC = 2.0 ** 64
"""The duration tables in the dot products are scaled by this power of two (exactly): every
nonzero table value, subnormal ones too, is then a normal number with all its digits, so a
product loses at most the smallest subnormal (``SUB``), whatever the weight."""
ISC = 1.0 / SC
LOG_SC = float(np.log(SC))
WMAX = 1e285
"""No linear weight above this: no sum of weights times scaled table values overflows."""
BIG = 1000.0
"""A logarithmic weight ``lg`` is stored as ``lg - BIG`` (below zero: it is below
``log WMAX + log RENORM_HI``)."""
LOG_WMAX = float(np.log(WMAX))
SCH = 2.0 ** 600
"""The second scale of the duration tables: a dot product whose terms are all below
``Z_HI`` (in the SC-scaled tables) is taken again in the tables scaled by this, where
products of weights and durations far below the normal range are normal numbers again."""
LOG_SCH = float(np.log(SCH))
Z_HI = 1e-150
SAFE = 1e17
"""A linear sum is taken as exact when it is this many times what it may have left out."""
SUB = 5e-324
"""What a product that underflows may lose (the smallest subnormal)."""
SAFE_SUB = SAFE * SUB * (1.0 + 2.0 ** -40)
"""``SAFE · SUB`` (rounded up), a normal number: the bounds are computed without a
subnormal operand or result (``n · SUB`` was the step's hottest instruction)."""
NEG_INF = -np.inf
LOG_RENORM_HI = float(np.log(RENORM_HI))
LOG_RENORM_LO = float(np.log(RENORM_LO))
FM = {"reassoc", "contract"}
"""numba fastmath flags for the dot products (vectorized sums; no finite-math assumption)."""


EXP_ZERO = -746.0
"""``exp(x)`` is exactly 0 below this (the smallest subnormal is ``exp(-744.44)``; libm's
exp reaches that result only through its slow underflow path)."""
ACC_SKIP = -37.0
"""A term ``exp(x)`` below this is under half an ulp of 1 (``exp(-36.8) < 2^-53``): added to
a sum that is at least 1 it leaves the sum as it is, to the bit."""


@njit(cache=True, inline="always")
def _lae(a, b):
    """log(exp(a) + exp(b)); without a call where ``exp`` of the difference is 0."""
    if a == NEG_INF:
        return b
    if b == NEG_INF:
        return a
    if a > b:
        return a + math.log1p(math.exp(b - a)) if b - a > EXP_ZERO else a + 0.0
    return b + math.log1p(math.exp(a - b)) if a - b > EXP_ZERO else b + 0.0


LOG_DROWNED = -50.0
"""In a sum of at most ``Dmax`` terms in log space, taken relative to its largest term (which
adds 1), a term below ``exp(-50)`` of it is skipped: all of them together are below
``110 · 2e-22``, far under the sum's own rounding (``2^-53``). Most logarithmic weights
are (measured on 2Dletters: 52 of 289 per sample are within 50 nats of their largest)."""


@njit(cache=True, inline="always")
def _acc(acc, m, v):
    """One term ``v`` of a sum in log space kept as ``exp(m) · acc`` (``acc >= 1`` once a
    term is in): the new (acc, m). No ``exp`` call where it could not change ``acc``."""
    if v > m:
        if m - v > EXP_ZERO:
            return acc * math.exp(m - v) + 1.0, v
        return acc * 0.0 + 1.0, v
    if v - m > ACC_SKIP:
        return acc + math.exp(v - m), m
    return acc, m


# fdlibm's log1p (e_log.c, s_log1p.c): log(1 + f) = f - hfsq + s (hfsq + R(s^2)), s = f/(2+f)
LN2_HI, LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
LG = (6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01,
      2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01,
      1.479819860511658591e-01)
MANT_BITS = (1 << 52) - 1
ONE_BITS = 1023 << 52
SQRT2 = math.sqrt(2.0)


@njit(cache=True, nogil=True, error_model="numpy")
def _log1p_into(o, u, mi, kf):
    """``o[j] <- log1p(o[j])`` for every ``o[j] >= 0`` (NaN where ``o[j]`` is not finite),
    within an ulp of libm's (fdlibm's algorithm), in loops without calls or branches that
    vectorize: a quarter of libm's time. ``u``, ``mi``, ``kf`` are scratch (as long as ``o``).
    The error model without division checks is what lets the divisions vectorize."""
    n = o.shape[0]
    for j in range(n):
        u[j] = 1.0 + o[j]
    ub = u.view(np.int64)
    for j in range(n):  # u = 2^k m, m in [1, 2)
        b = ub[j]
        mi[j] = (b & MANT_BITS) | ONE_BITS
        kf[j] = float((b >> 52) - 1023)
    mf = mi.view(np.float64)
    g1, g2, g3, g4, g5, g6, g7 = LG
    for j in range(n):
        m = mf[j]
        big = m > SQRT2  # m in [sqrt(2)/2, sqrt(2))
        f = (0.5 * m if big else m) - 1.0
        k = kf[j] + (1.0 if big else 0.0)
        oj = o[j]
        uj = u[j]
        # the rounding error of u = 1 + o, relative to u
        c = ((1.0 - (uj - oj)) if uj >= 2.0 else (oj - (uj - 1.0))) / uj
        s = f / (2.0 + f)
        z = s * s
        w = z * z
        r = z * (g1 + w * (g3 + w * (g5 + w * g7))) + w * (g2 + w * (g4 + w * g6))
        hfsq = 0.5 * f * f
        o[j] = k * LN2_HI - ((hfsq - (s * (hfsq + r) + (k * LN2_LO + c))) - f)


@njit(cache=True, nogil=True)
def emissions(X, WT, WmuT, const, gaussian, t_power, out):
    """Emission log-densities ``out[q, j]`` of samples ``X[q]`` (whitened distance through the
    lower-triangular matrices, stored by entry across the L·K states: ``WT[a, b, j]``
    (D, D, L·K), ``WmuT[a, j]`` (D, L·K), so that every loop runs over all states at once
    and vectorizes); False if any is not finite."""
    LK = const.shape[0]
    return _emissions(X, WT, WmuT, const, gaussian, t_power, out, np.empty(LK),
                      np.empty(0 if gaussian else LK, dtype=np.int64),
                      np.empty(0 if gaussian else LK))


@njit(cache=True, nogil=True)
def _emissions(X, WT, WmuT, const, gaussian, t_power, out, y, mi, kf):
    """:func:`emissions` with its scratch given (``y``, and ``mi``, ``kf`` unless
    ``gaussian``: as long as ``const``)."""
    m, D = X.shape
    LK = const.shape[0]
    bad = False
    for q in range(m):
        o = out[q]
        if D == 4:  # (2-d positions and velocities) in one pass, the same operations
            _distances4(X[q], WT, WmuT, o, LK)
        else:
            for j in range(LK):
                o[j] = 0.0
            for a in range(D):
                wm = WmuT[a]
                for j in range(LK):
                    y[j] = -wm[j]
                for b in range(a + 1):
                    xb = X[q, b]
                    w = WT[a, b]
                    for j in range(LK):
                        y[j] += w[j] * xb
                for j in range(LK):
                    o[j] += y[j] * y[j]
        if gaussian:
            for j in range(LK):
                o[j] = const[j] - o[j]
        else:
            _log1p_into(o, y, mi, kf)
            for j in range(LK):
                o[j] = const[j] + t_power * o[j]
        for j in range(LK):  # v - v is 0 exactly where v is finite, else NaN
            v = o[j]
            bad |= (v - v) != 0.0
    return not bad


@njit(cache=True, inline="always")
def _distances4(x, WT, WmuT, o, LK):
    """:func:`_emissions`' squared distances ``o`` for D = 4, in one loop over the states
    (instead of 18 over memory), every state's operations in the general loops' order
    (``y = -Wmu_a; y += W_ab x_b`` for b = 0..a; ``o = 0; o += y²`` for a = 0..3): the
    same numbers, to the bit."""
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    # one flat array each (W by entry (a, b), Wmu by a): few pointers, so that the loop
    # vectorizes (LLVM checks each pair of arrays that may overlap, up to a few)
    w = WT.reshape(16 * LK)
    m = WmuT.reshape(4 * LK)
    for j in range(LK):
        y = -m[j] + w[j] * x0
        acc = 0.0 + y * y
        y = (-m[LK + j] + w[4 * LK + j] * x0) + w[5 * LK + j] * x1
        acc += y * y
        y = ((-m[2 * LK + j] + w[8 * LK + j] * x0) + w[9 * LK + j] * x1) + w[10 * LK + j] * x2
        acc += y * y
        y = ((((-m[3 * LK + j] + w[12 * LK + j] * x0) + w[13 * LK + j] * x1)
              + w[14 * LK + j] * x2) + w[15 * LK + j] * x3)
        o[j] = acc + y * y


@njit(cache=True, fastmath=FM)
def _ring_dot(Wn, wo, T2, to, a, n, D, off):
    """Σ over ``n`` (at most D) slots of the ring at ``Wn[wo:wo + D]`` from slot ``a`` on
    (wrapping at D), of ``max(w, 0)`` times the table at ``T2[to:to + 2D]`` from ``a + off``
    on. Straight-line code around two loops with unsigned indices: they vectorize, and
    numba can drop the reference counts of the arrays (atomic operations that cost more
    than the sums where the function branches)."""
    n1 = max(min(n, D - a), 0)
    n2 = max(n - n1, 0)
    acc = 0.0
    b = uint64(wo + a)
    c = uint64(to + a + off)
    for i in range(uint64(n1)):
        acc += max(Wn[b + i], 0.0) * T2[c + i]
    b = uint64(wo)
    c = uint64(to + off)
    for i in range(uint64(n2)):
        acc += max(Wn[b + i], 0.0) * T2[c + i]
    return acc


@njit(cache=True, fastmath=FM)
def _band_sums(Wn, wb, p2, pb, s2, sb, n):
    """``Σ_i max(w_i, 0) p2[pb + i]`` and ``Σ_i max(w_i, 0) s2[sb + i]`` over the ``n``
    weights ``w_i = Wn[wb + i]``: what ends and what goes on, one pass over contiguous
    memory. Its own function for the fastmath flags (the sums reassociated: vectorized,
    4 lanes at a time), which the rest of the step does not get; no branch inside, so numba
    drops the arrays' reference counts."""
    se = 0.0
    sm = 0.0
    w0 = uint64(wb)
    p0 = uint64(pb)
    s0 = uint64(sb)
    for i in range(uint64(n)):
        w = max(Wn[w0 + i], 0.0)
        se += w * p2[p0 + i]
        sm += w * s2[s0 + i]
    return se, sm


@njit(cache=True, inline="always")
def _slot(cur, t, s, D):
    """The ring slot of start sample ``s`` (``s % D``, with ``cur = t % D``; t - s <= D)."""
    sl = cur - (t - s)
    return sl + D if sl < 0 else sl


@njit(cache=True)
def _log_sum(Wn, wo, sl, s0, s1, D, logT, j, t, de):
    """log Σ_s w_s T(t - s + de) over the linear weights of s0..s1 (``sl``: the slot of s0),
    every term in log space (``logT[j, e - 1]``), the ring at ``Wn[wo:wo + D]``."""
    m = NEG_INF
    acc = 0.0
    for s in range(s0, s1 + 1):
        x = Wn[wo + sl]
        sl += 1
        if sl == D:
            sl = 0
        if x <= 0.0:  # none, or a logarithmic weight
            continue
        lt = logT[j, t - s + de - 1]
        if lt == NEG_INF:
            continue
        acc, m = _acc(acc, m, math.log(x) + lt)
    return m + math.log(acc) if m > NEG_INF else NEG_INF


@njit(cache=True)
def _rescale(Wn, wo, sl, s0, s1, D, d, meta, j):
    """Every weight of start samples s0..s1 (``sl``: the slot of s0) relative to a scale
    ``d`` higher (d may be < 0): weights that leave [TINY, WMAX] become logarithms, logarithms
    that come back into it linear again. Writes the state's ``meta[j]`` = (logarithmic
    weights, the largest of them, the largest linear weight)."""
    f = math.exp(-d) if -690.0 < d < 690.0 else 0.0
    nside = 0
    hi = NEG_INF
    wmax = 0.0
    for _ in range(s0, s1 + 1):
        x = Wn[wo + sl]
        if x != 0.0:
            done = False
            if x > 0.0 and f > 0.0:
                v = x * f
                if TINY <= v <= WMAX:
                    Wn[wo + sl] = v
                    if v > wmax:
                        wmax = v
                    done = True
            if not done:
                lg = (math.log(x) if x > 0.0 else x + BIG) - d
                if LOG_TINY <= lg <= LOG_WMAX:
                    v = math.exp(lg)
                    Wn[wo + sl] = v
                    if v > wmax:
                        wmax = v
                else:
                    Wn[wo + sl] = lg - BIG
                    nside += 1
                    if lg > hi:
                        hi = lg
        sl += 1
        if sl == D:
            sl = 0
    meta[j, 0] = nside
    meta[j, 1] = hi
    meta[j, 2] = wmax


@njit(cache=True, inline="always")
def _side(nside, side_hi, sc):
    """What the ``nside`` logarithmic weights of a state (the largest ``side_hi``) may add to
    a linear sum in the units of tables scaled by ``sc``: ``nside · exp(side_hi) · sc``, 0
    without an ``exp`` call where that is 0 anyway (no weight, or ``exp`` underflows to 0).
    Scalars only: an inlined function that takes an array costs two atomic reference counts
    per call."""
    if nside > 0.0 and side_hi > EXP_ZERO:
        return nside * math.exp(min(side_hi, 700.0)) * sc
    return 0.0


EXP_690 = math.exp(-690.0) * (1.0 + 1e-12)
"""Above ``exp(x)`` for every ``x <= -690`` (libm's exp is within an ulp and increasing)."""


@njit(cache=True, inline="always")
def _side_ub(nside, side_hi, sc):
    """An upper bound of :func:`_side` without an ``exp`` call where every logarithmic
    weight is below ``exp(-690)`` (the usual case: a weight becomes a logarithm below
    ``TINY``), else :func:`_side` itself. A linear sum shown exact against this bound is
    exact against :func:`_side` (the rounded sums and products are monotonic); only where it
    is not is the bound taken again with :func:`_side` (``_side_ub(..) == _side(..)``
    tells)."""
    if nside > 0.0 and side_hi <= -690.0:
        return nside * EXP_690 * sc
    return _side(nside, side_hi, sc)


@njit(cache=True, inline="always")
def _threshold(side, n_terms):
    """``SAFE`` times what a linear sum over ``n_terms`` weights of a state may have left
    out: the products' rounding below the normal range (``SUB`` each) and its logarithmic
    weights (``side``, from :func:`_side`). The sum is exact when it is at least this."""
    return n_terms * SAFE_SUB + SAFE * side


@njit(cache=True)
def _exact_sum(Wn, wo, T2h, to, lin, sl, n, D, off, logT, s0, t, de, meta, j, stats, which):
    """log Σ w_s T(t - s + de) over the ``n`` start samples from ``s0`` (slot ``sl``), exact,
    where the dot product ``lin`` of the linear weights with the SC-scaled table (``T2``)
    could not be shown to be: the logarithmic weights summed in log space on their own; the
    linear ones by ``lin`` where it is exact by itself, else by the same dot product with
    the table scaled by 2^600 (``T2h``: products far below the normal range are normal
    there; used only when every term of ``lin`` is below ``Z_HI``, so none overflows) where
    that is exact, else term by term in log space."""
    m = NEG_INF
    acc = 0.0
    if meta[j, 0] > 0.0:  # the logarithmic weights: pass 0 their largest term, pass 1
        nside = 0  # their sum relative to it, without the terms it drowns
        hi = NEG_INF
        for p in range(2):
            if p == 1 and m == NEG_INF:
                break
            x_sl = sl
            for i in range(n):
                x = Wn[wo + x_sl]
                x_sl += 1
                if x_sl == D:
                    x_sl = 0
                if x < 0.0:
                    v = x + BIG + logT[j, t - s0 - i + de - 1]
                    if p == 1:
                        if v - m > LOG_DROWNED:
                            acc += math.exp(v - m)
                        continue
                    nside += 1
                    if x + BIG > hi:
                        hi = x + BIG
                    if v > m:
                        m = v
        if which == 11:
            # the mass sums over the whole band: count what is still there (the logarithmic
            # weights of segments that have ended are gone), so later steps' bounds are tight
            meta[j, 0] = nside
            meta[j, 1] = hi
    lside = m + math.log(acc) if m > NEG_INF else NEG_INF
    floor = n * SAFE_SUB
    if lin >= floor:
        stats[which] += 1
        return _lae(math.log(lin) - LOG_SC, lside)
    if lin < Z_HI:
        lh = _ring_dot(Wn, wo, T2h, to, sl, n, D, off)
        if lh >= floor:
            stats[which + 1] += 1
            return _lae(math.log(lh) - LOG_SCH, lside)
    stats[which + 2] += 1
    return _lae(_log_sum(Wn, wo, sl, s0, s0 + n - 1, D, logT, j, t, de), lside)


@njit(cache=True)
def _mass(Wn, wo, sl, a, b, D, s2, s2h, to, off_m, logs, t, meta, j, stats):
    """The state's mass relative to its scale after a rescale, exact (the logarithmic
    weights included where they matter)."""
    n = b - a + 1
    sm = _ring_dot(Wn, wo, s2, to, sl, n, D, off_m)
    if (sm >= _threshold(_side_ub(meta[j, 0], meta[j, 1], SC), n)
            or sm >= _threshold(_side(meta[j, 0], meta[j, 1], SC), n)):
        return sm * ISC
    lm = _exact_sum(Wn, wo, s2h, to, sm, sl, n, D, off_m, logs, a, t, 1, meta, j, stats, 11)
    return math.exp(lm) if lm > NEG_INF else 0.0


@njit(cache=True)
def _step(t, llrow, L, K, Wn, lon, hin, Gn, Mn, mt, cn, lln, pn,
          p2, s2, p2h, s2h, logp, logs, inv_s1, e_lo, e_hi, log_pi, pred, pred_a, pred_w, R,
          roff, ended, elog, inflow, inlog, stats):
    """One sample (its index ``t`` in the letter, emissions ``llrow``) for one session, given
    by its rows (see :func:`_session`): state ``j``'s ring is ``Wn[roff[j]:roff[j] + R[j]]``,
    ``cn[j]`` its slot of sample ``t`` (``t % R[j]``, kept by counting: no division), its
    tables ``p2[2 roff[j]:2 (roff[j] + R[j])]`` (likewise ``s2``, and ``p2h``, ``s2h`` scaled
    by 2^600); ``lln`` the letters' log-likelihoods, ``pn`` the states' probabilities."""
    P = pred.shape[1]
    for l in range(L):
        base = l * K
        if t > 0 and lln[l] == NEG_INF:
            continue  # a dead letter stays dead
        if t == 0:
            # every slot of the letter's rings cleared: outside its band a ring holds zeros
            # (what the whole-ring sums below rely on)
            for i in range(roff[base], roff[base + K - 1] + R[base + K - 1]):
                Wn[i] = 0.0
            for k in range(K):
                j = base + k
                mt[j, 0] = 0.0
                mt[j, 1] = NEG_INF
                mt[j, 2] = inv_s1[j]
                mt[j, 3] = 0.0
                cn[j] = 0
                if log_pi[j] > NEG_INF:
                    Gn[j] = log_pi[j]
                    Wn[roff[j]] = inv_s1[j]
                    lon[j] = 0
                    hin[j] = 0
                    Mn[j] = 1.0
                else:
                    Gn[j] = NEG_INF
                    lon[j] = 1
                    hin[j] = 0
                    Mn[j] = 0.0
        else:
            # what ends (exactly t - s samples long) and what goes on, per state
            for k in range(K):
                j = base + k
                a, b = lon[j], hin[j]
                ended[j] = 0.0
                elog[j] = NEG_INF
                if b < a:
                    Mn[j] = 0.0
                    continue
                D = R[j]
                r0 = roff[j]
                c = cn[j]
                off_e = D - c if c > 0 else 0  # p2[2 r0 + s % D + off_e] = p(t - s)
                off_m = off_e - 1 if off_e > 0 else D - 1  # s2[.. + off_m] = S(t - s + 1)
                eh = e_hi[j]
                a1 = max(a, t + 1 - eh)  # the segments that can go on: a1..b
                # one pass over them for both sums: what ends, p(t - s) (0 below the
                # support), and what goes on, S(t - s + 1)
                se = 0.0
                sm = 0.0
                sl = _slot(c, t, a1, D) if b >= a1 else 0
                oldest = a <= t - eh <= b  # the oldest segment (slot c) can only end
                w_old = Wn[r0 + c]
                if b >= a1 and 4 * (b - a1 + 1) >= 3 * D:
                    # the band fills most of the ring (the whole pass costs at most 4/3 of
                    # the band's, and saves the wrap), and outside the band the ring
                    # holds zeros: one pass over the whole ring, contiguous, without the
                    # wrap; slot c (whose mass table entry is S(1), the tables' period)
                    # held out of it
                    Wn[r0 + c] = 0.0
                    se, sm = _band_sums(Wn, r0, p2, 2 * r0 + off_e, s2, 2 * r0 + off_m, D)
                    Wn[r0 + c] = w_old
                    stats[14] += 1
                elif b >= a1:
                    # the ring from slot sl to its end, then from its start
                    n1 = min(b - a1 + 1, D - sl)
                    se, sm = _band_sums(Wn, r0 + sl, p2, 2 * r0 + sl + off_e, s2,
                                        2 * r0 + sl + off_m, n1)
                    n2 = b - a1 + 1 - n1
                    if n2 > 0:
                        se2, sm2 = _band_sums(Wn, r0, p2, 2 * r0 + off_e, s2, 2 * r0 + off_m,
                                              n2)
                        se += se2
                        sm += sm2
                if oldest:
                    se += max(w_old, 0.0) * p2[2 * r0 + D]
                e0 = max(a, t - eh)
                e1 = min(b, t - e_lo[j])
                # the logarithmic weights' share of both bounds, first an upper bound
                # (``bound``), their exact share only where that does not show a sum exact
                # (the ended sum's exact path below leaves mt[j] as it is)
                side = _side_ub(mt[j, 0], mt[j, 1], SC)
                bound = side > 0.0 and mt[j, 1] <= -690.0
                if e1 >= e0:
                    ok = se >= _threshold(side, e1 - e0 + 1)
                    if not ok and bound:
                        side = _side(mt[j, 0], mt[j, 1], SC)
                        bound = False
                        ok = se >= _threshold(side, e1 - e0 + 1)
                    if ok:
                        if se >= 1e-280:
                            ended[j] = se * ISC
                        elif se > 0.0:  # exact, but below the normal range unscaled
                            elog[j] = math.log(se) - LOG_SC
                    else:
                        elog[j] = _exact_sum(Wn, r0, p2h, 2 * r0, se, _slot(c, t, e0, D),
                                             e1 - e0 + 1, D, off_e, logp, e0, t, 0, mt, j,
                                             stats, 8)
                a = a1  # segments that cannot go on are gone (the oldest: its slot cleared)
                lon[j] = a
                Wn[r0 + c] = 0.0
                if b < a:
                    Mn[j] = 0.0
                    continue
                stats[7] += b - a + 1
                exact = sm >= _threshold(side, b - a + 1)
                if not exact and bound:
                    exact = sm >= _threshold(_side(mt[j, 0], mt[j, 1], SC), b - a + 1)
                if exact and sm * ISC >= RENORM_LO:
                    Mn[j] = sm * ISC
                    continue
                if exact:
                    lm = math.log(sm) - LOG_SC
                else:  # the logarithmic weights may matter: the exact sum
                    lm = _exact_sum(Wn, r0, s2h, 2 * r0, sm, sl, b - a + 1, D,
                                    off_m, logs, a, t, 1, mt, j, stats, 11)
                    if LOG_RENORM_LO <= lm <= LOG_RENORM_HI:
                        Mn[j] = math.exp(lm)
                        continue
                # out of range: rescale to the mass
                stats[1] += 1
                if lm == NEG_INF:
                    Mn[j] = 0.0
                    lon[j] = 1
                    hin[j] = 0
                    for i in range(r0, r0 + D):  # the band emptied: its ring cleared
                        Wn[i] = 0.0
                    continue
                _rescale(Wn, r0, sl, a, b, D, lm, mt, j)
                Gn[j] += lm
                mt[j, 3] = 0.0  # exp(G) changed: not cached
                Mn[j] = 1.0  # by construction (lm is the log of the mass)
                if ended[j] > 0.0:  # what ended, relative to the new scale
                    elog[j] = math.log(ended[j]) - lm
                    ended[j] = 0.0
                elif elog[j] > NEG_INF:
                    elog[j] -= lm
            # what ended enters the next states at elapsed 1 (start sample t); all inflows
            # first, from the scales of t - 1
            for k in range(K):
                j = base + k
                acc = 0.0
                alog = NEG_INF
                gj = Gn[j]
                for q in range(P):
                    src = pred[j, q]
                    if src < 0:
                        break
                    es = ended[src]
                    if es > 0.0:
                        ej = mt[j, 3]
                        if ej > 0.0 and mt[src, 3] > 0.0:  # exp(G) of both, cached
                            cc = es * pred_a[j, q] * (mt[src, 3] / ej)
                            if TINY <= cc <= RENORM_HI:
                                acc += cc
                                continue
                        if gj > NEG_INF:
                            d = Gn[src] - gj
                            if -600.0 < d < 600.0:
                                cc = es * pred_a[j, q] * math.exp(d)
                                if TINY <= cc <= RENORM_HI:
                                    acc += cc
                                    continue
                        alog = _lae(alog, Gn[src] + math.log(es) + pred_w[j, q])
                    elif elog[src] > NEG_INF:
                        alog = _lae(alog, Gn[src] + elog[src] + pred_w[j, q])
                inflow[j] = acc
                inlog[j] = alog  # absolute (not relative to G[j])
                stats[6] += 1
            for k in range(K):
                j = base + k
                acc = inflow[j]
                alog = inlog[j]
                if acc == 0.0 and alog == NEG_INF:
                    continue
                D = R[j]
                r0 = roff[j]
                c = cn[j]
                a, b = lon[j], hin[j]
                if b < a or Gn[j] == NEG_INF:
                    # the first segment of the state: its scale is the inflow
                    if b >= a:  # (a band without a scale: its ring cleared)
                        for i in range(r0, r0 + D):
                            Wn[i] = 0.0
                    g = alog
                    if acc > 0.0:
                        g = _lae(g, Gn[j] + math.log(acc))
                    Gn[j] = g
                    Wn[r0 + c] = inv_s1[j]
                    lon[j] = t
                    hin[j] = t
                    mt[j, 0] = 0.0
                    mt[j, 1] = NEG_INF
                    mt[j, 2] = inv_s1[j]
                    Mn[j] = 1.0
                    continue
                if alog > NEG_INF:  # relative to the state's scale, in log space
                    stats[2] += 1
                    d = alog - Gn[j]
                    if acc > 0.0:
                        d = _lae(d, math.log(acc))
                    v = math.exp(d) if LOG_TINY <= d <= LOG_RENORM_HI else -1.0
                else:
                    v = acc if acc <= RENORM_HI else -1.0
                    d = math.log(acc) if v < 0.0 else 0.0  # read only where v is not used
                sl = _slot(c, t, b + 1, D)
                for _ in range(b + 1, t):  # clear the slots between the band and the new one
                    Wn[r0 + sl] = 0.0
                    sl += 1
                    if sl == D:
                        sl = 0
                hin[j] = t
                if v > 0.0:
                    w = v * inv_s1[j]
                    Wn[r0 + c] = w
                    if w > mt[j, 2]:
                        mt[j, 2] = w
                    Mn[j] += v
                    if Mn[j] <= RENORM_HI:
                        continue
                elif d > LOG_RENORM_HI:  # the new segment outweighs the state: rescale
                    stats[3] += 1
                    sla = _slot(c, t, a, D)
                    _rescale(Wn, r0, sla, a, t - 1, D, d, mt, j)
                    Gn[j] += d
                    Wn[r0 + c] = inv_s1[j]
                    if inv_s1[j] > mt[j, 2]:
                        mt[j, 2] = inv_s1[j]
                    Mn[j] = _mass(Wn, r0, sla, a, t, D, s2, s2h, 2 * r0, D - 1 - c, logs, t,
                                  mt, j, stats)
                else:  # far below the state's weights: a logarithm
                    stats[5] += 1
                    lw = d + math.log(inv_s1[j])
                    Wn[r0 + c] = lw - BIG
                    mt[j, 0] += 1.0
                    if lw > mt[j, 1]:
                        mt[j, 1] = lw
                if Mn[j] > RENORM_HI:
                    stats[4] += 1
                    sh = math.log(Mn[j])
                    sla = _slot(c, t, a, D)
                    _rescale(Wn, r0, sla, a, t, D, sh, mt, j)
                    Gn[j] += sh
                    Mn[j] = _mass(Wn, r0, sla, a, t, D, s2, s2h, 2 * r0, D - 1 - c, logs, t,
                                  mt, j, stats)
        # the sample: every state's log scale moves by its emission; renormalize the letter
        # (every mass is within [RENORM_LO, RENORM_HI]: the largest scale is the reference)
        smax = NEG_INF
        for k in range(K):
            j = base + k
            if Mn[j] > 0.0:
                Gn[j] += llrow[j]
                if Gn[j] > smax:
                    smax = Gn[j]
        if smax == NEG_INF:
            lln[l] = NEG_INF
            for k in range(K):
                pn[base + k] = 0.0
            continue
        tot = 0.0
        for k in range(K):
            j = base + k
            w = 0.0
            ew = 0.0
            if Mn[j] > 0.0:
                dg = Gn[j] - smax
                if dg > -745.0:
                    ew = math.exp(dg)
                    w = ew * Mn[j]
            mt[j, 3] = ew
            pn[base + k] = w
            tot += w
            c = cn[j] + 1  # the slot of the next sample
            cn[j] = 0 if c == R[j] else c
        norm = smax + math.log(tot)
        inv = 1.0 / tot
        for k in range(K):
            j = base + k
            pn[base + k] *= inv
            Gn[j] -= norm
            # exp(G), cached for the next step's inflows where it is a normal number
            ew = mt[j, 3] * inv
            mt[j, 3] = ew if ew >= 1e-290 and mt[j, 3] >= 1e-290 else 0.0
        lln[l] = norm if t == 0 else lln[l] + norm


@njit(cache=True, inline="always")
def _best_state(pn, base, K):
    """The letter's most likely state: the first largest of ``pn[base:base + K]``."""
    kb = 0
    pb = -1.0
    for k in range(K):
        if pn[base + k] > pb:
            pb = pn[base + k]
            kb = k
    return kb


@njit(cache=True)
def _outputs(q, L, K, lln, pn, temperature, log_prior, uniform, out_post, out_ll, outi):
    """Sample ``q``'s posterior, log-likelihoods (``out_post[q]``, ``out_ll[q]``), top letter
    and every letter's most likely state (``outi[q, 0]``, ``outi[q, 1:]``)."""
    best = NEG_INF
    top = 0
    for l in range(L):
        v = lln[l] / temperature
        if not uniform:
            v += log_prior[l]
        out_post[q, l] = v
        out_ll[q, l] = lln[l]
        if v > best:
            best = v
            top = l
    outi[q, 0] = top
    tot = 0.0
    for l in range(L):
        v = math.exp(out_post[q, l] - best) if best > NEG_INF else 0.0
        out_post[q, l] = v
        tot += v
    for l in range(L):
        out_post[q, l] = out_post[q, l] / tot if tot > 0.0 else 0.0
        outi[q, l + 1] = _best_state(pn, l * K, K)


# The packed layout (see :class:`teleseg.recognition.engine.NumbaEngine`): the kernels take
# a few flat arrays and cut their views out of them, because every array argument of a
# compiled function costs its own unboxing at each call from Python (41 arrays took about
# 10 us, a tenth of an update; 19 arguments 1.3 us). All of them are parts of one float and
# one integer buffer (F_PARTS, I_PARTS below): an update takes 7 arguments. ``lay`` holds
# the offsets, in this order:
FT_FIELDS = ("p2", "s2", "p2h", "s2h", "logp", "logs", "inv_s1", "log_pi", "pred_a", "pred_w")
"""The float tables (``FT``)."""
IT_FIELDS = ("e_lo", "e_hi", "R", "roff", "pred")
"""The integer tables (``IT``)."""
FS_FIELDS = ("W", "G", "M", "meta", "probs", "loglik")
"""A session's float state, one row of ``FS`` per session."""
IS_FIELDS = ("lo", "hi", "cur", "t")
"""A session's integer state, one row of ``IS``."""
SCR_FIELDS = ("ended", "elog", "inflow", "inlog")
"""Scratch per state (``SCR``)."""
N_STATS = 16
"""Counters of the kernel's paths (``NumbaEngine.stats``, diagnostics and the paths' tests)."""
EM_FIELDS = ("WT", "WmuT", "const", "log_prior")
"""The emissions and the prior over letters (``EM``)."""
_FT, _IT = 0, len(FT_FIELDS) + 1
_FS = _IT + len(IT_FIELDS) + 1
_IS = _FS + len(FS_FIELDS) + 1
_EM = _IS + len(IS_FIELDS) + 1
_DIMS = _EM + len(EM_FIELDS) + 1
"""``lay[_DIMS:]``: Dmax, the predecessors per state P, the features D."""
F_PARTS = ("FT", "EM", "PAR", "SCR", "EY", "LL", "FS")
"""An engine's one float buffer ``F``: the float tables, the emissions, the parameters
(``t_power``), the scratch, the emissions' scratch (2 L·K), the emissions of a batch (n,
L·K), the sessions' float state (n rows)."""
I_PARTS = ("LAY", "IT", "STATS", "MI", "IDX0", "IS")
"""Its one integer buffer ``I``: this layout, the integer tables, the paths' counters, the
emissions' integer scratch (L·K), session 0's index, the sessions' integer state."""
_BUF = _DIMS + 3
"""``lay[_BUF:]``: the offsets of :data:`F_PARTS` in ``F`` (and its end), then of
:data:`I_PARTS` in ``I`` (and its end)."""
_PAR = _BUF + len(F_PARTS) + len(I_PARTS) + 2
"""``lay[_PAR:]``: sessions n, letters L, states K, gaussian, uniform prior."""
N_LAY = _PAR + 5


@njit(cache=True)
def _tables(FT, IT, lay, lk):
    """The tables' views: (p2, s2, p2h, s2h, logp, logs, inv_s1, e_lo, e_hi, log_pi, pred,
    pred_a, pred_w, R, roff), the argument order of :func:`_step`."""
    dm = lay[_DIMS]
    P = lay[_DIMS + 1]
    o = lay[_FT:_FT + len(FT_FIELDS) + 1]
    u = lay[_IT:_IT + len(IT_FIELDS) + 1]
    return (FT[o[0]:o[1]], FT[o[1]:o[2]], FT[o[2]:o[3]], FT[o[3]:o[4]],
            FT[o[4]:o[5]].reshape((lk, dm)), FT[o[5]:o[6]].reshape((lk, dm)), FT[o[6]:o[7]],
            IT[u[0]:u[1]], IT[u[1]:u[2]], FT[o[7]:o[8]], IT[u[4]:u[5]].reshape((lk, P)),
            FT[o[8]:o[9]].reshape((lk, P)), FT[o[9]:o[10]].reshape((lk, P)), IT[u[2]:u[3]],
            IT[u[3]:u[4]])


@njit(cache=True)
def _session(FS, IS, n, lay, lk):
    """Session ``n``'s rows: (W, lo, hi, G, M, meta (lk, 4), cur, loglik, probs)."""
    o = lay[_FS:_FS + len(FS_FIELDS) + 1]
    u = lay[_IS:_IS + len(IS_FIELDS) + 1]
    f = FS[n]
    i = IS[n]
    return (f[o[0]:o[1]], i[u[0]:u[1]], i[u[1]:u[2]], f[o[1]:o[2]], f[o[2]:o[3]],
            f[o[3]:o[4]].reshape((lk, 4)), i[u[2]:u[3]], f[o[5]:o[6]], f[o[4]:o[5]])


@njit(cache=True)
def _scratch(SCR, lk):
    """The scratch's views, one per state each (:data:`SCR_FIELDS`)."""
    return SCR[0:lk], SCR[lk:2 * lk], SCR[2 * lk:3 * lk], SCR[3 * lk:4 * lk]


@njit(cache=True)
def _update(X, idx, L, K, EM, gaussian, t_power, temperature, uniform, FS, IS, FT, IT, SCR,
            ll, lay, outf, outi, stats, y, mi, kf):
    """Emissions of samples ``X[q]`` and one step of sessions ``idx[q]``; returns 0 (nothing
    changed) if an emission is not finite, else 1. Writes the posterior over letters and the
    log-likelihoods into ``outf[0, q]``, ``outf[1, q]``, the top letter and every letter's most
    likely state into ``outi[q, 0]``, ``outi[q, 1:]``. ``y``, ``mi``, ``kf``: the emissions'
    scratch."""
    lk = L * K
    D = lay[_DIMS + 2]
    e = lay[_EM:_EM + len(EM_FIELDS) + 1]
    if not _emissions(X, EM[e[0]:e[1]].reshape((D, D, lk)), EM[e[1]:e[2]].reshape((D, lk)),
                      EM[e[2]:e[3]], gaussian, t_power, ll, y, mi, kf):
        return 0
    log_prior = EM[e[3]:e[4]]
    (p2, s2, p2h, s2h, logp, logs, inv_s1, e_lo, e_hi, log_pi, pred, pred_a, pred_w, R,
     roff) = _tables(FT, IT, lay, lk)
    ended, elog, inflow, inlog = _scratch(SCR, lk)
    ti = lay[_IS + 3]  # the column of t in IS
    out_post = outf[0]
    out_ll = outf[1]
    for q in range(idx.shape[0]):
        n = idx[q]
        t = IS[n, ti]
        Wn, lon, hin, Gn, Mn, mt, cn, lln, pn = _session(FS, IS, n, lay, lk)
        _step(t, ll[q], L, K, Wn, lon, hin, Gn, Mn, mt, cn, lln, pn, p2, s2, p2h, s2h,
              logp, logs, inv_s1, e_lo, e_hi, log_pi, pred, pred_a, pred_w, R, roff, ended,
              elog, inflow, inlog, stats)
        IS[n, ti] = t + 1
        _outputs(q, L, K, lln, pn, temperature, log_prior, uniform, out_post, out_ll, outi)
    return 1


@njit(cache=True, inline="always")
def _call(X, idx, F, I, temperature, outf, outi):
    """:func:`_update` with every array cut out of the engine's two buffers (see
    :data:`F_PARTS`, :data:`I_PARTS`)."""
    lay = I[:N_LAY]
    b = lay[_BUF:_BUF + len(F_PARTS) + 1]
    c = lay[_BUF + len(F_PARTS) + 1:_PAR]
    n, L, K = lay[_PAR], lay[_PAR + 1], lay[_PAR + 2]
    lk = L * K
    ey = F[b[4]:b[5]]
    return _update(X, idx, L, K, F[b[1]:b[2]], lay[_PAR + 3] != 0, F[b[2]], temperature,
                   lay[_PAR + 4] != 0, F[b[6]:b[7]].reshape((n, (b[7] - b[6]) // max(n, 1))),
                   I[c[5]:c[6]].reshape((n, (c[6] - c[5]) // max(n, 1))), F[b[0]:b[1]],
                   I[c[1]:c[2]], F[b[3]:b[4]], F[b[5]:b[6]].reshape((n, lk)), lay, outf, outi,
                   I[c[2]:c[3]], ey[:lk], I[c[3]:c[4]], ey[lk:])


@njit(cache=True)
def update(X, idx, F, I, temperature, outf, outi):
    """Emissions of samples ``X[q]`` (m, D) and one step of sessions ``idx[q]`` of the engine
    whose buffers are ``F``, ``I``; the return value and the outputs ``outf`` (2, m, L),
    ``outi`` (m, L + 1) of :func:`_update`."""
    return _call(X, idx, F, I, temperature, outf, outi)


@njit(cache=True)
def update_one(x, F, I, temperature, outf, outi, o):
    """:func:`update` of session 0 alone, from its sample ``x`` (D,), into the outputs'
    row ``k`` (``o = 2 L k``): the posterior and the log-likelihoods into ``outf[o:o + L]``,
    ``outf[o + L:o + 2 L]``, the top letter and the states into ``outi[u]``,
    ``outi[u + 1:u + L + 1]`` (``u = (L + 1) k``). One call takes 7 arguments (a compiled
    call costs per argument: 19 took 1.3 µs, 7 take 0.5). 3 if ``x`` does not have the
    models' D features (nothing changed)."""
    if x.shape[0] != I[_DIMS + 2]:
        return 3
    L = I[_PAR + 1]
    c = I[_BUF + len(F_PARTS) + 1:_PAR]
    u = o // 2 * (L + 1) // L
    return _call(x.reshape((1, x.shape[0])), I[c[4]:c[5]], F, I, temperature,
                 outf[o:o + 2 * L].reshape((2, 1, L)), outi[u:u + L + 1].reshape((1, L + 1)))


@njit(cache=True, nogil=True)
def run(LL, L, K, FS, IS, FT, IT, SCR, lay, out_ll, out_state, want_state, stats):
    """Whole sequences: session ``n`` filters ``LL[n]`` (T, L·K emission log-densities) from
    its first sample; ``out_ll[n, t]`` the prefix log-likelihoods, ``out_state[n, t]`` every
    letter's most likely state (if ``want_state``)."""
    N, T, _ = LL.shape
    lk = L * K
    (p2, s2, p2h, s2h, logp, logs, inv_s1, e_lo, e_hi, log_pi, pred, pred_a, pred_w, R,
     roff) = _tables(FT, IT, lay, lk)
    ended, elog, inflow, inlog = _scratch(SCR, lk)
    ti = lay[_IS + 3]
    for n in range(N):
        Wn, lon, hin, Gn, Mn, mt, cn, lln, pn = _session(FS, IS, n, lay, lk)
        for t in range(T):
            _step(t, LL[n, t], L, K, Wn, lon, hin, Gn, Mn, mt, cn, lln, pn, p2, s2, p2h, s2h,
                  logp, logs, inv_s1, e_lo, e_hi, log_pi, pred, pred_a, pred_w, R, roff,
                  ended, elog, inflow, inlog, stats)
            for l in range(L):
                out_ll[n, t, l] = lln[l]
                if want_state:
                    out_state[n, t, l] = _best_state(pn, l * K, K)
        IS[n, ti] = T


@njit(cache=True)
def log_beta(W, lo, hi, G, tcount, logs, e_hi, R, roff, L, K, out):
    """``out[n, j, e - 1]`` = log β of every session's entries (normalized per letter)."""
    N = W.shape[0]
    Dmax = out.shape[2]
    for n in range(N):
        t = tcount[n] - 1  # the last sample's index
        for j in range(L * K):
            for e in range(Dmax):
                out[n, j, e] = NEG_INF
            if t < 0 or G[n, j] == NEG_INF:
                continue
            for s in range(max(lo[n, j], t + 1 - e_hi[j]), hi[n, j] + 1):
                x = W[n, roff[j] + s % R[j]]
                if x == 0.0:
                    continue
                e = t - s + 1
                lt = logs[j, e - 1]
                if lt == NEG_INF:
                    continue
                out[n, j, e - 1] = G[n, j] + (math.log(x) if x > 0.0 else x + BIG) + lt


@njit(cache=True, nogil=True)
def nll_sums(d, gap, taus, out):
    """``out[i]`` = Σ over prefixes of ``gap / τ_i + log Σ_l exp(d[.., l] / τ_i)`` (the
    calibration's NLL before the mean), ``d`` (m, L) each prefix's log-likelihoods minus
    their largest (<= 0), ``gap`` (m,) the true letter's distance to it. Terms whose
    exponential underflows to 0 are skipped (what ``np.exp`` gives them)."""
    m, L = d.shape
    for i in range(taus.shape[0]):
        inv = 1.0 / taus[i]
        cut = -745.2 * taus[i]  # exp(v / τ) is 0 below this
        tot = 0.0
        for q in range(m):
            acc = 0.0
            for l in range(L):
                v = d[q, l]
                if v > cut:
                    acc += math.exp(v * inv)
            tot += gap[q] * inv + math.log(acc)
        out[i] = tot
