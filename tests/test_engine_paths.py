"""The compiled engine's exact sums (``recognition/_fast.py``): every path it takes at the
sharpest duration models the calibration can choose, checked against the log-space oracle,
and its rings as long as the durations' support."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.data.features import features, retimed
from teleseg.recognition import LetterFilter
from teleseg.recognition.calibrate import MIN_DURATION_SCALE
from teleseg.recognition.engine import NumbaEngine, numba_available

from .test_recognition import _check_against_oracle

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba not installed (the fast "
                                "extra)")

PATHS = {8: "ended: linear sum exact beside the logarithmic weights",
         9: "ended: the 2^600-scaled tables",
         10: "ended: term by term in log space",
         11: "mass: linear sum exact beside the logarithmic weights",
         1: "mass rescaled",
         14: "both sums over the whole ring (the band fills it)"}


def test_sharpest_durations_at_any_tempo_take_every_exact_path(small_bank, small_data):
    """Durations x1/32 and x1/64 (the sharpest the calibration tries), operators at 0.5x and
    2x, Student-t emissions: every prefix log-likelihood equals the log-space oracle's
    (1e-9 relative), and between them the letters took each of the exact sums' paths."""
    taken = np.zeros(16, dtype=np.int64)
    for scale in (1 / 32, MIN_DURATION_SCALE):
        p = small_bank.recognition_hsmm(scale)
        for tempo in (0.5, 2.0):
            for lab in ("B", "O"):
                x = features(retimed(small_data[lab].pos[2], tempo), small_data.dt)
                f = LetterFilter(p, dof=3.0, engine="numba")
                _check_against_oracle(f, x, p, None, 3.0)
                taken += f._engine.stats
    missing = [what for i, what in PATHS.items() if taken[i] == 0]
    assert not missing, f"paths not exercised: {missing}"


def test_rings_hold_the_duration_support_only(small_bank):
    """A state's ring is as long as its longest possible duration (shorter than Dmax at
    sharp durations: on 2Dletters at x1/32, 39 slots on average against 110)."""
    p = small_bank.recognition_hsmm(1 / 32)
    L, K, D = p.duration_pmf.shape
    e = NumbaEngine(p, 3)
    support = (p.duration_pmf > 0).reshape(L * K, D)
    longest = D - support[:, ::-1].argmax(-1)
    assert e.W.shape == (3, int(longest.sum()))
    assert e.W.shape[1] < L * K * D


def test_the_compiled_nll_over_temperatures_equals_numpy():
    """The calibration's NLL at every temperature in one compiled pass: the numbers of the
    numpy form, also where most letters' terms underflow (gaps of thousands of nats)."""
    from teleseg.recognition.calibrate import _NLL, TEMPERATURES

    rng = np.random.default_rng(3)
    ll = -np.abs(rng.normal(size=(12, 40, 26))) * rng.choice([1, 30, 3000], size=(12, 40, 26))
    y = rng.integers(26, size=12)
    nll = _NLL([ll, 0.5 * ll], y)
    got = nll.many(TEMPERATURES)
    for tau in TEMPERATURES:
        np.testing.assert_allclose(got[tau], nll(tau), rtol=1e-12)


def test_calibration_folds_in_threads_give_the_sequential_numbers(small_data, monkeypatch):
    """The calibration's two folds side by side in threads: the same NLLs, to the last
    digit, as one after the other."""
    from teleseg.cloud.train import TrainConfig
    from teleseg.recognition.calibrate import calibrate_temperature

    cfg = TrainConfig(n_states=6, max_iter=15)
    kw = dict(dofs=(3.0,), duration_scales=(1.0, 0.25), extend=False)
    monkeypatch.setenv("TELESEG_CALIBRATION_THREADS", "1")
    one = calibrate_temperature(small_data, cfg, **kw)
    monkeypatch.setenv("TELESEG_CALIBRATION_THREADS", "2")
    two = calibrate_temperature(small_data, cfg, **kw)
    assert one == two


def test_the_bounds_on_logarithmic_weights_cover_every_one_still_in_a_band(small_bank,
                                                                           small_data):
    """The linear sums are taken as exact from a bound on the logarithmic weights each state
    holds (their count and the largest, ``meta[..., 0:2]``), recounted by the exact sums over
    a whole band: after every sample, at the sharpest durations and both extreme tempi, the
    bound covers every logarithmic weight still in a band (and the exact paths ran)."""
    from teleseg.recognition import _fast

    recounts = 0
    for scale, tempo, lab in ((1 / 32, 0.5, "B"), (1 / 32, 2.0, "O"),
                              (MIN_DURATION_SCALE, 0.5, "O"), (MIN_DURATION_SCALE, 2.0, "B")):
        p = small_bank.recognition_hsmm(scale)
        x = features(retimed(small_data[lab].pos[2], tempo), small_data.dt)
        f = LetterFilter(p, dof=3.0, engine="numba")
        e = f._engine
        for t in range(len(x)):
            f.update(x[t])
            for j in range(e.R.size):
                lo, hi = int(e.lo[0, j]), int(e.hi[0, j])
                slots = [e.roff[j] + s % e.R[j] for s in range(max(lo, t + 1 - e.R[j]), hi + 1)]
                w = e.W[0, slots]
                side = w[w < 0] + _fast.BIG
                assert e.meta[0, j, 0] >= side.size
                if side.size:  # (a logarithm stored as lg - BIG: back to an ulp of it)
                    assert e.meta[0, j, 1] >= side.max() - 1e-12 * abs(side.max())
        recounts += e.stats[11]
    assert recounts > 0  # the recount ran


def test_the_bound_of_the_logarithmic_weights_skips_exp_only_where_it_is_zero():
    """The logarithmic weights' share of a linear sum's bound, ``nside · exp(hi) · SC``, is
    taken without calling ``exp`` where that gives 0: every value of the full formula, to
    the bit, also across the underflow (subnormal results down to -745.13) and above 700."""
    import math

    from teleseg.recognition import _fast

    his = np.concatenate([np.linspace(-800.0, 720.0, 30001),
                          [-746.0, -745.2, -745.13, -745.0, -744.44, -708.4, -np.inf, 700.0]])
    for nside in (0.0, 1.0, 7.0):
        for hi in his:
            want = nside * math.exp(min(hi, 700.0)) * _fast.SC if nside > 0.0 else 0.0
            assert _fast._side(nside, hi, _fast.SC) == want, (nside, hi)


def test_the_cheap_bound_of_the_logarithmic_weights_is_never_below_their_share():
    """Without an ``exp`` call the share of the logarithmic weights is bounded from above
    (every weight below exp(-690)); the bound is never below the share, and is the share
    itself above -690 (else a sum would be taken as exact that is not)."""
    import math

    from teleseg.recognition import _fast

    his = np.concatenate([np.linspace(-760.0, 710.0, 20001), [-690.0, -689.999, -np.inf]])
    for nside in (1.0, 3.0, 1e4):
        for hi in his:
            share = _fast._side(nside, hi, _fast.SC)
            ub = _fast._side_ub(nside, hi, _fast.SC)
            assert ub >= share, (nside, hi)
            if hi > -690.0:
                assert ub == share
            assert share == nside * math.exp(min(hi, 700.0)) * _fast.SC


def test_log_space_sums_skip_exp_only_where_it_changes_nothing():
    """``_lae`` and the log-space accumulation ``_acc`` skip ``exp`` where it cannot change
    the result: the same bits as the plain formulas, for differences across both
    thresholds (-746 for ``_lae``, -37 for a term added to a sum >= 1)."""
    import math

    from teleseg.recognition import _fast

    rng = np.random.default_rng(0)
    diffs = np.concatenate([np.linspace(-800.0, 0.0, 8001), -36.0 - 2.0 * rng.random(4000)])
    for a in (0.0, 1e-300, 3e-17, -2.5, 700.0):
        for d in diffs:
            b = a + d
            want = a + math.log1p(math.exp(b - a))
            assert _fast._lae(a, b) == want and _fast._lae(b, a) == want, (a, d)
    for _ in range(300):  # sums of terms spread over many nats, in any order
        v = rng.choice([0.0, -30.0, -37.0, -40.0, -800.0]) + rng.normal(size=40) * \
            rng.choice([0.5, 5.0, 50.0, 500.0])
        acc, m = 0.0, -np.inf
        acc_ref, m_ref = 0.0, -np.inf
        for x in v:
            acc, m = _fast._acc(acc, m, x)
            if x > m_ref:
                acc_ref, m_ref = acc_ref * math.exp(m_ref - x) + 1.0, x
            else:
                acc_ref += math.exp(x - m_ref)
        assert (acc, m) == (acc_ref, m_ref)


def test_the_exactness_threshold_is_safe_times_what_a_sum_may_leave_out():
    """A linear sum is taken as exact when it is at least ``_threshold``: ``SAFE`` times
    what it may have left out (``SUB`` per product, and the logarithmic weights' share),
    computed in normal numbers only; never below that (to rounding), and not far above."""
    from fractions import Fraction

    from teleseg.recognition import _fast

    rng = np.random.default_rng(1)
    shares = np.concatenate([[0.0], 10.0 ** rng.uniform(-300, 10, 3000)])
    for side in shares:
        for n in (1, 7, 39, 110, 2600):
            want = Fraction(_fast.SAFE) * (n * Fraction(_fast.SUB) + Fraction(side))
            got = Fraction(_fast._threshold(side, n))
            assert want * (1 - Fraction(1, 2 ** 50)) <= got <= want * (1 + Fraction(1, 2 ** 30))


def test_one_session_takes_the_short_path_with_the_general_paths_results(small_bank,
                                                                         small_data):
    """A single-session filter on the compiled engine updates through the engine's
    ``stepper`` (the Remote's call): at every sample the same posterior, log-likelihoods,
    top letter and states, of the same types and shapes, as the general path, and the
    results kept from earlier samples are still those (fresh arrays, not overwritten); a
    letter that cannot start stays dead on both; a sample as a list, read-only,
    non-contiguous or float32 goes through a copy to the same numbers; a refused sample or
    one of the wrong shape changes nothing on either."""
    import dataclasses

    p0 = small_bank.recognition_hsmm(0.25)
    pi = p0.initial_probs.copy()
    pi[1] = 0.0
    p = dataclasses.replace(p0, initial_probs=pi)
    x = features(small_data["P"].pos[1], small_data.dt)
    short, general = LetterFilter(p, dof=3.0), LetterFilter(p, dof=3.0)
    general._step1 = None
    assert short._step1 is not None and short.engine == "numba"
    calls = []
    orig = short._step1
    short._step1 = lambda *a: (lambda r: calls.append(type(r) is not int) or r)(orig(*a))
    wide = np.repeat(x, 2, axis=1)  # wide[t, ::2] is x[t], not contiguous
    ro = x.copy()
    ro.setflags(write=False)
    kept = []
    for t in range(len(x)):
        xt = (x[t], x[t].tolist(), ro[t], wide[t, ::2], x[t].astype(np.float32))[t % 5]
        a, b = short.update(xt), general.update(x[t] if t % 5 < 4 else xt)
        kept.append((a, b))
        assert a.log_likelihood[1] == -np.inf
    for a, b in kept:
        for u, v in zip(a, b, strict=True):
            u, v = np.asarray(u), np.asarray(v)
            assert u.shape == v.shape and u.dtype == v.dtype
            np.testing.assert_array_equal(u, v)
    assert sum(calls) == len(x)  # every sample through the short path's kernel
    for f in (short, general):
        with pytest.raises(ValueError, match="refused"):
            f.update(np.array([1e160, 0.0, 0.0, 0.0]))
        with pytest.raises(ValueError, match="sample has shape"):
            f.update(np.zeros(3))
        with pytest.raises(ValueError, match="sample has shape"):
            f.update(np.zeros((1, 4)))
        assert f.t == len(x)
    np.testing.assert_array_equal(short.result().log_likelihood,
                                  general.result().log_likelihood)


def test_filters_built_in_threads_while_others_update(small_bank, small_data):
    """Filters built and updated in threads at once (the calibration's folds do): no
    filter closes the kernel's compilation to the others (a short path that did raised
    "compilation disabled" in a thread whose warm-up was still compiling), and each
    gives the numbers of one built alone."""
    from concurrent.futures import ThreadPoolExecutor

    from teleseg.recognition import _fast

    p = small_bank.recognition_hsmm(0.25)
    x = features(small_data["B"].pos[0], small_data.dt)
    alone = LetterFilter(p, dof=3.0)
    want = [alone.update(v).log_likelihood for v in x[:20]]

    def job(_):
        f = LetterFilter(p, dof=3.0)
        return [f.update(v).log_likelihood for v in x[:20]]

    with ThreadPoolExecutor(4) as ex:
        for got in ex.map(job, range(8)):
            np.testing.assert_array_equal(np.array(got), np.array(want))
    assert getattr(_fast.update_one, "_can_compile", True)


def test_the_emissions_squared_distances_are_the_general_loops_numbers_to_the_bit():
    """The compiled emissions take D = 4 (2-d positions and velocities) in one fused loop:
    every squared distance is, to the bit, what the general loops' order of operations gives
    (``y = -Wmu_a``, ``y += W_ab x_b`` for b <= a, ``o += y²``, here in numpy), and so is
    the general loop (D = 3, 5); a sample that is not finite is refused."""
    from teleseg.recognition import _fast

    rng = np.random.default_rng(4)
    for D in (3, 4, 5):
        lk = 37
        WT = np.tril(rng.normal(size=(lk, D, D)) * 10.0 ** rng.uniform(-3, 3, (lk, 1, 1)))
        WT = np.ascontiguousarray(WT.transpose(1, 2, 0))
        WmuT = rng.normal(size=(D, lk)) * 50.0
        const = rng.normal(size=lk)
        X = rng.normal(size=(6, D)) * 20.0
        want = np.empty((6, lk))
        for q in range(6):
            o = np.zeros(lk)
            for a in range(D):
                y = -WmuT[a]
                for b in range(a + 1):
                    y = y + WT[a, b] * X[q, b]
                o = o + y * y
            want[q] = const - o
        got = np.empty((6, lk))
        assert _fast.emissions(X, WT, WmuT, const, True, 0.0, got)
        assert np.array_equal(got, want), D
        X[4, D - 1] = np.nan
        assert not _fast.emissions(X, WT, WmuT, const, True, 0.0, got)
        X[4, D - 1] = np.inf
        assert not _fast.emissions(X, WT, WmuT, const, False, -2.5, got)


def test_the_vectorized_log1p_of_the_student_t_emissions_is_within_an_ulp_of_libm():
    """The Student-t emissions take ``log1p`` of every squared distance in vectorized
    loops (fdlibm's algorithm): within an ulp of libm's over the whole range of doubles
    (tiny distances, where ``1 + o`` rounds, included), NaN where the distance is not
    finite (so the sample is refused as before)."""
    import math

    from teleseg.recognition import _fast

    rng = np.random.default_rng(2)
    o = np.concatenate([10.0 ** rng.uniform(-24, 308, 200000), rng.random(100000) * 4,
                        [0.0, 5e-324, 1e-300, 1.1e-16, 2.2e-16, 0.41421356237, 1.0, 2.0,
                         2.0 ** 53, 2.0 ** 53 + 2, 1.7e308]])
    want = np.array([math.log1p(v) for v in o])
    got = o.copy()
    n = o.size
    _fast._log1p_into(got, np.empty(n), np.empty(n, dtype=np.int64), np.empty(n))
    assert np.all(np.abs(got - want) <= np.spacing(np.abs(want)))
    bad = np.array([np.inf, np.nan, 1.0])
    _fast._log1p_into(bad, np.empty(3), np.empty(3, dtype=np.int64), np.empty(3))
    assert np.isnan(bad[:2]).all() and bad[2] == math.log1p(1.0)


def test_the_logarithmic_weights_sum_drops_only_terms_it_drowns():
    """The exact sum takes the logarithmic weights relative to their largest term and skips
    those below exp(-50) of it: the log of their sum as math.fsum gives it, to 1e-15
    (terms 31 nats down still count; the skipped ones could not change a double)."""
    import math

    from teleseg.recognition import _fast

    rng = np.random.default_rng(4)
    for _ in range(200):
        n = int(rng.integers(5, 40))
        D = 40
        rel = rng.choice([0.0, -3.0, -31.0, -31.5, -45.0, -49.0, -60.0, -800.0], size=n)
        rel[rng.integers(n)] = 0.0
        v = rel + rng.normal(scale=0.01, size=n) - 1.0  # log weight + log table, near 0
        logT = np.log(rng.uniform(0.1, 1.0, size=(1, D)))
        lg = v - logT[0, n - 1 - np.arange(n)]  # the term of slot i uses logT[0, n - 1 - i]
        W = np.zeros(D)
        W[:n] = lg - _fast.BIG
        meta = np.array([[float(n), lg.max(), 0.0, 0.0]])
        got = _fast._exact_sum(W, 0, np.ones(2 * D), 0, 0.0, 0, n, D, 0, logT, 0, n - 1, 1,
                               meta, 0, np.zeros(14, dtype=np.int64), 8)
        terms = (W[:n] + _fast.BIG) + logT[0, n - 1 - np.arange(n)]  # as stored
        m = terms.max()
        want = m + math.log(math.fsum(np.exp(terms - m)))
        assert abs(got - want) <= 1e-15, (got, want)


def _outside_bands(e, n=0):
    """Session ``n``'s ring entries outside every state's band (start samples lo..hi)."""
    t = int(e.t[n]) - 1
    out = []
    for j in range(e.R.size):
        r, o = int(e.R[j]), int(e.roff[j])
        live = {s % r for s in range(e.lo[n, j], e.hi[n, j] + 1)} if t >= 0 else set()
        out += [e.W[n, o + i] for i in range(r) if i not in live]
    return np.array(out)


def test_rings_hold_zeros_outside_the_bands_across_letters(small_bank, small_data):
    """The sums over a whole ring (taken where the band fills it) count every slot: outside
    its band a ring must hold zeros, after every sample and after a reset, when the session
    filters its next letter (here at 0.5x, where bands fill their rings, and at 2x, where
    segments leave them), and the numbers stay the oracle's."""
    p = small_bank.recognition_hsmm(1 / 8)
    f = LetterFilter(p, dof=3.0, engine="numba")
    e = f._engine
    seen = 0
    for tempo, lab in ((0.5, "B"), (2.0, "O"), (0.5, "C")):
        x = features(retimed(small_data[lab].pos[1], tempo), small_data.dt)
        f.reset()
        for t in range(len(x)):
            f.update(x[t])
            assert not np.any(_outside_bands(e)), (lab, t)
        seen += e.stats[14]
        _check_against_oracle(f, x, p, None, 3.0)  # the same filter, reset by the check
    assert seen > 0
