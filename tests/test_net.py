"""Link models and scenarios: statistics per model (fixed seeds), determinism, delivery modes,
impairments, trace replay and parameter errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from teleseg.net import (
    SCENARIOS,
    BernoulliLoss,
    ConstantDelay,
    Duplication,
    GilbertElliott,
    Link,
    LinkStats,
    LogNormalDelay,
    Outage,
    Reorder,
    ShiftedGamma,
    TraceDelay,
    TraceFormatError,
    UniformJitter,
    get_scenario,
    list_scenarios,
    make_scenario,
    measure,
)

N = 50_000
TIMES = np.arange(N) / 100.0  # 100 Hz


def delays_of(link: Link, times=TIMES) -> np.ndarray:
    """First-copy delay per message, NaN if lost."""
    out = np.full(len(times), np.nan)
    for i, t in enumerate(times):
        arr = link.send(t, i)
        if arr:
            out[i] = arr[0][0] - t
    return out


# ---------------------------------------------------------------------------- delay models


def test_constant_delay():
    d = delays_of(Link(ConstantDelay(0.05)), TIMES[:100])
    np.testing.assert_allclose(d, 0.05, rtol=0, atol=1e-12)
    assert Link(0.05).send(1.0, "m") == [(1.05, "m")]


def test_uniform_jitter_stats():
    model = UniformJitter(0.3, 0.1)
    d = delays_of(Link(model, seed=3))
    assert d.min() >= 0.2 and d.max() <= 0.4
    assert abs(d.mean() - 0.3) < 1e-3
    assert abs(np.quantile(d, 0.9) - model.quantile(0.9)) < 2e-3
    # uniform: Kolmogorov-Smirnov against U(0.2, 0.4)
    assert stats.kstest(d, stats.uniform(0.2, 0.2).cdf).pvalue > 1e-3


def test_uniform_jitter_clipped_at_zero():
    model = UniformJitter(0.01, 0.03)
    d = delays_of(Link(model, seed=1))
    assert d.min() == 0.0
    assert abs(np.mean(d == 0.0) - 0.5 * 0.02 / 0.03) < 0.01  # P(base + U < 0) = 1/3
    assert abs(d.mean() - model.mean()) < 5e-4


def test_shifted_gamma_stats():
    model = ShiftedGamma(shift=0.02, mean_extra=0.01, shape=1.5)
    d = delays_of(Link(model, seed=4))
    assert d.min() >= 0.02
    assert abs(d.mean() - 0.03) < 2e-4
    for q in (0.5, 0.9, 0.99):
        assert abs(np.quantile(d, q) - model.quantile(q)) < 0.03 * model.quantile(q)
    assert stats.kstest(d - 0.02, stats.gamma(1.5, scale=0.01 / 1.5).cdf).pvalue > 1e-3


def test_lognormal_stats():
    model = LogNormalDelay(median=0.05, sigma=0.5, shift=0.01)
    d = delays_of(Link(model, seed=5))
    assert abs(np.median(d) - 0.06) < 1e-3
    assert abs(d.mean() - model.mean()) / model.mean() < 0.01
    assert abs(np.quantile(d, 0.99) - model.quantile(0.99)) / model.quantile(0.99) < 0.05


@pytest.mark.parametrize("cls,kw", [(ShiftedGamma, {"shape": 2.0}), (LogNormalDelay, {})])
def test_fit_mean_p99(cls, kw):
    m = cls.fit(6.5e-3, 9.9e-3, q=0.99, **kw)
    assert m.mean() == pytest.approx(6.5e-3, rel=1e-9)
    assert m.quantile(0.99) == pytest.approx(9.9e-3, rel=1e-9)


def test_sum_delay():
    model = ConstantDelay(0.1) + UniformJitter(0.0, 0.0) + ShiftedGamma(0.0, 0.02, 2.0)
    assert len(model.parts) == 3
    d = delays_of(Link(model, seed=2), TIMES[:20_000])
    assert abs(d.mean() - model.mean()) < 5e-4
    assert d.min() >= 0.1


# ---------------------------------------------------------------------------- loss models


def test_bernoulli_loss_rate():
    d = delays_of(Link(0.01, loss=BernoulliLoss(0.1), seed=6))
    assert abs(np.mean(np.isnan(d)) - 0.1) < 0.01
    assert Link(0.01, loss=0.1, seed=6).loss == BernoulliLoss(0.1)


def test_gilbert_elliott_long_run_rate_and_bursts():
    ge = GilbertElliott(p_gb=0.02, p_bg=0.25, loss_good=0.001, loss_bad=0.6)
    expect = (0.25 * 0.001 + 0.02 * 0.6) / 0.27
    assert ge.stationary_loss_rate() == pytest.approx(expect)
    times = np.arange(200_000) * 1e-3
    s = measure(Link(0.01, loss=ge, seed=7), times)
    assert abs(s.loss_rate - expect) < 0.1 * expect
    # bursty: P(lost | previous lost) far above the marginal loss rate
    lost = np.isnan(delays_of(Link(0.01, loss=ge, seed=8), times[:100_000]))
    cond = np.mean(lost[1:][lost[:-1]])
    assert cond > 3 * lost.mean()


def test_loss_model_shared_between_links_keeps_separate_state():
    ge = GilbertElliott(0.05, 0.2)
    a1, a2 = Link(0.0, loss=ge, seed=1), Link(0.0, loss=ge, seed=1)
    b = Link(0.0, loss=ge, seed=2)
    ra = [bool(a1.send(t, 0)) for t in TIMES[:2000]]
    for t in TIMES[:2000]:
        b.send(t, 0)  # interleaved use of the same model object by another link
    rb = [bool(a2.send(t, 0)) for t in TIMES[:2000]]
    assert ra == rb


# ---------------------------------------------------------------------------- determinism


def test_deterministic_for_seed_and_different_across_seeds():
    def run(seed):
        link = Link(ShiftedGamma(0.01, 0.01), loss=GilbertElliott(0.05, 0.3),
                    duplication=Duplication(0.05, 0.001), reorder=Reorder(0.05, 0.02),
                    seed=seed)
        return [link.send(t, i) for i, t in enumerate(TIMES[:3000])]

    assert run(11) == run(11)
    assert run(11) != run(12)


def test_reset_replays():
    link = Link(UniformJitter(0.1, 0.05), loss=0.1, seed=np.random.SeedSequence(5))
    first = [link.send(t, i) for i, t in enumerate(TIMES[:500])]
    link.reset()
    assert [link.send(t, i) for i, t in enumerate(TIMES[:500])] == first


# ---------------------------------------------------------------------------- modes


def test_datagram_reorders_under_jitter():
    s = measure(Link(UniformJitter(0.3, 0.1), mode="datagram", seed=1), TIMES[:5000])
    assert s.reordered > 1000


def test_stream_never_reorders_and_is_slower_than_datagram():
    model = UniformJitter(0.3, 0.1)
    dg = delays_of(Link(model, mode="datagram", seed=9), TIMES[:5000])
    sm = delays_of(Link(model, mode="stream", seed=9), TIMES[:5000])
    assert np.all(sm >= dg)  # same seed, no loss: running max of the datagram arrivals
    np.testing.assert_array_equal(sm + TIMES[:5000],
                                  np.maximum.accumulate(dg + TIMES[:5000]))
    assert sm.mean() > dg.mean() + 0.02  # jitter piles up behind slow messages
    s = measure(Link(model, mode="stream", seed=9), TIMES[:5000])
    assert s.reordered == 0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1),
       gaps=st.lists(st.floats(0.0, 0.5, allow_nan=False), min_size=1, max_size=80),
       loss=st.floats(0.0, 0.6), jitter=st.floats(0.0, 0.3),
       reorder_p=st.floats(0.0, 1.0))
def test_stream_arrivals_non_decreasing(seed, gaps, loss, jitter, reorder_p):
    link = Link(UniformJitter(0.2, jitter) + ShiftedGamma(0.0, 0.05, 0.7),
                loss=GilbertElliott(0.1, 0.3, 0.0, loss), reorder=Reorder(reorder_p, 0.4),
                duplication=Duplication(0.5, 0.01), outage=[(1.0, 2.0), (3.0, 3.5)],
                mode="stream", rto=0.25, seed=seed)
    t, last = 0.0, -math.inf
    for g in gaps:
        t += g
        arr = link.send(t, None)
        assert len(arr) <= 1  # no duplicates in a stream
        for a, _ in arr:
            assert a >= last and a >= t
            last = a


def test_stream_retransmits_after_rto():
    # sends 10 s apart: no head-of-line blocking, so each delay is 0.1 + k * rto with k the
    # number of lost attempts, geometric with P(k >= 1) = p
    link = Link(ConstantDelay(0.1), loss=BernoulliLoss(0.5), mode="stream", rto=0.3, seed=3)
    times = np.arange(4000) * 10.0
    delays = delays_of(link, times)
    assert not np.any(np.isnan(delays))  # nothing given up
    k = (delays - 0.1) / 0.3
    assert np.allclose(k, np.round(k), atol=1e-6)
    k = np.round(k)
    assert abs(np.mean(k >= 1) - 0.5) < 0.03
    assert abs(np.mean(k) - 1.0) < 0.1  # mean of a geometric number of failures


def test_stream_gives_up_after_max_retries():
    link = Link(0.1, loss=1.0, mode="stream", max_retries=3, seed=0)
    assert link.send(0.0, "x") == []
    assert Link(0.1, loss=1.0, mode="datagram").send(0.0, "x") == []


def test_duplication_produces_duplicates():
    link = Link(0.05, duplication=Duplication(0.2, extra_delay=0.01), seed=4, record=True)
    for i, t in enumerate(TIMES[:5000]):
        arr = link.send(t, i)
        if len(arr) == 2:
            assert arr[1][0] == pytest.approx(arr[0][0] + 0.01)
            assert arr[0][1] == arr[1][1] == i
    s = link.stats()
    assert abs(s.n_duplicates / 5000 - 0.2) < 0.03
    assert s.loss_rate == 0.0
    # stream mode de-duplicates
    st_link = Link(0.05, duplication=Duplication(1.0), mode="stream")
    assert all(len(st_link.send(t, 0)) == 1 for t in TIMES[:100])


def test_explicit_reorder():
    link = Link(0.05, reorder=Reorder(0.1, extra=0.1), seed=5)
    s = measure(link, TIMES[:5000])  # 10 ms spacing, held 100 ms: overtaken by later ones
    assert abs(s.reordered / 5000 - 0.1) < 0.02
    assert measure(Link(0.05), TIMES[:5000]).reordered == 0


def test_outage_datagram_and_stream():
    out = Outage([(1.0, 2.0)])
    dg = Link(0.05, outage=out, mode="datagram")
    sm = Link(0.05, outage=[(1.0, 2.0)], mode="stream")
    times = np.arange(0, 300) / 100.0
    for t in times:
        a, b = dg.send(t, t), sm.send(t, t)
        if 1.0 <= t < 2.0:
            assert a == []
            assert b == [(pytest.approx(2.05), t)]  # held until the end, then sent
        else:
            assert a == [(pytest.approx(t + 0.05), t)]
            assert b == [(pytest.approx(t + 0.05), t)]
    assert Outage([(3, 4), (1, 2), (1.5, 2.5)]).intervals == ((1, 2.5), (3, 4))


def test_link_stats_reorder_count_and_nan():
    s = LinkStats.from_records([(0.0, (0.5,)), (0.1, (0.3,)), (0.2, (0.4,)), (0.3, ()),
                                (0.4, (0.6, 0.7))])
    assert (s.n_sent, s.n_delivered, s.n_duplicates) == (5, 4, 1)
    assert s.loss_rate == 0.2
    assert s.reordered == 1  # message 0 arrived after 1 and 2
    assert s.max == pytest.approx(0.5) and s.min == pytest.approx(0.2)
    empty = LinkStats.from_records([(0.0, ())])
    assert empty.loss_rate == 1.0 and math.isnan(empty.mean)


def test_send_times_must_not_go_back():
    link = Link(0.1)
    link.send(1.0, 0)
    with pytest.raises(ValueError, match="t_send"):
        link.send(0.5, 0)
    with pytest.raises(ValueError, match="t_send"):
        link.send(math.nan, 0)


# ---------------------------------------------------------------------------- trace replay


def write(path, text):
    path.write_text(text)
    return path


def test_trace_from_csv(tmp_path):
    p = write(tmp_path / "owd.csv", "t,delay\n# comment\n0.0,0.1\n1.0,0.3\n\n2.0,0.2\n")
    lin = TraceDelay.from_csv(p)
    step = TraceDelay.from_csv(p, interpolation="step")
    rng = np.random.default_rng(0)
    assert lin.sample(0.5, rng) == pytest.approx(0.2)
    assert step.sample(0.5, rng) == pytest.approx(0.1)
    assert step.sample(1.0, rng) == pytest.approx(0.3)
    assert lin.sample(-1.0, rng) == pytest.approx(0.1)  # before: first delay
    assert lin.sample(9.0, rng) == pytest.approx(0.2)   # after: last delay held
    looped = TraceDelay.from_csv(p, interpolation="step", loop=True)  # period 3 s
    assert looped.sample(3.5, rng) == pytest.approx(0.1)
    assert looped.sample(4.5, rng) == pytest.approx(0.3)
    link = Link(lin, seed=0)
    assert link.send(0.5, "m") == [(pytest.approx(0.7), "m")]


@pytest.mark.parametrize("text,line,what", [
    ("time,delay\n0,0.1\n", 1, "header"),
    ("t,delay\n0,0.1\n1,0.2,3\n", 3, "2 columns"),
    ("t,delay\n0,0.1\n1,abc\n", 3, "not a number"),
    ("t,delay\n0,0.1\n1,-0.2\n", 3, "delay must be >= 0"),
    ("t,delay\n0,0.1\n0,0.2\n", 3, "increase"),
    ("t,delay\n0,0.1\n1,nan\n", 3, "finite"),
])
def test_trace_bad_files(tmp_path, text, line, what):
    p = write(tmp_path / "bad.csv", text)
    with pytest.raises(TraceFormatError, match=what) as ei:
        TraceDelay.from_csv(p)
    assert f"{p}:{line}:" in str(ei.value)
    assert isinstance(ei.value, ValueError)


def test_trace_empty_files(tmp_path):
    with pytest.raises(TraceFormatError, match="empty"):
        TraceDelay.from_csv(write(tmp_path / "e.csv", ""))
    with pytest.raises(TraceFormatError, match="no rows"):
        TraceDelay.from_csv(write(tmp_path / "h.csv", "t,delay\n"))
    with pytest.raises(FileNotFoundError):
        TraceDelay.from_csv(tmp_path / "missing.csv")


# ---------------------------------------------------------------------------- parameters


@pytest.mark.parametrize("make,name", [
    (lambda: ConstantDelay(-1), "d"),
    (lambda: UniformJitter(0.1, -0.1), "jitter"),
    (lambda: UniformJitter(math.nan, 0.1), "base"),
    (lambda: ShiftedGamma(0.0, 0.0), "mean_extra"),
    (lambda: ShiftedGamma(0.0, 0.1, shape=0), "shape"),
    (lambda: ShiftedGamma(-0.1, 0.1), "shift"),
    (lambda: LogNormalDelay(0.0, 0.1), "median"),
    (lambda: LogNormalDelay(0.1, -1), "sigma"),
    (lambda: BernoulliLoss(1.5), "p"),
    (lambda: GilbertElliott(-0.1, 0.5), "p_gb"),
    (lambda: GilbertElliott(0.1, 0.5, loss_bad=2), "loss_bad"),
    (lambda: GilbertElliott(0.0, 0.0), "p_gb"),
    (lambda: Duplication(0.1, -1), "extra_delay"),
    (lambda: Reorder(2, 0.1), "p"),
    (lambda: Outage([(2.0, 1.0)]), "intervals"),
    (lambda: Link(0.1, mode="tcp"), "mode"),
    (lambda: Link(0.1, rto=0), "rto"),
    (lambda: Link(0.1, max_retries=-1), "max_retries"),
    (lambda: Link(-0.1), "delay"),
    (lambda: TraceDelay([0, 0], [0.1, 0.1]), "times"),
    (lambda: TraceDelay([0, 1], [0.1, 0.1], interpolation="cubic"), "interpolation"),
    (lambda: make_scenario("same-region", jitter=-1), "jitter"),
])
def test_bad_parameters_name_the_parameter(make, name):
    with pytest.raises(ValueError, match=name):
        make()


# ---------------------------------------------------------------------------- scenarios


def test_scenario_registry():
    names = list_scenarios()
    for n in ("same-region", "5g-uplink", "washington-london", "dallas-tokyo",
              "frankfurt-tokyo", "sydney-sao-paulo", "jittery-300", "paper-0.5", "paper-1.5"):
        assert n in names and n in SCENARIOS
    with pytest.raises(ValueError, match="known scenarios: same-region, 5g-uplink"):
        make_scenario("mars-rover")
    with pytest.raises(ValueError, match=r"\(0, 1.5\]"):
        make_scenario("paper-2")
    assert get_scenario("paper-250ms").mean_one_way == pytest.approx(0.25)
    up, down = make_scenario("paper-0.9")
    assert up.send(0.0, "x") == [(pytest.approx(0.9), "x")]


@pytest.mark.parametrize("name,rtt", [("same-region", 2e-3), ("washington-london", 75e-3),
                                      ("dallas-tokyo", 143e-3), ("frankfurt-tokyo", 232e-3),
                                      ("sydney-sao-paulo", 328e-3)])
def test_rtt_scenarios_one_way_is_half(name, rtt):
    up, down = make_scenario(name, seed=1, mode="datagram")
    su, sd = measure(up, TIMES[:5000]), measure(down, TIMES[:5000])
    for s in (su, sd):
        assert s.mean == pytest.approx(rtt / 2, rel=0.01)
    assert su.mean + sd.mean == pytest.approx(rtt, rel=0.01)


def test_5g_uplink_mean_and_p99():
    up, _ = make_scenario("5g-uplink", seed=0, mode="datagram")
    s = measure(up, np.arange(200_000) * 1e-3)
    assert s.mean == pytest.approx(6.5e-3, rel=0.01)
    assert s.p99 == pytest.approx(9.9e-3, rel=0.02)
    # with extra jitter the mean stays
    up, _ = make_scenario("5g-uplink", seed=0, jitter=1e-3, mode="datagram")
    assert measure(up, TIMES[:20_000]).mean == pytest.approx(6.5e-3, rel=0.01)


def test_jittery_300_and_independent_directions():
    up, down = make_scenario("jittery-300", seed=3, mode="datagram")
    du, dd = delays_of(up, TIMES[:5000]), delays_of(down, TIMES[:5000])
    assert du.min() >= 0.2 and du.max() <= 0.4 and abs(du.mean() - 0.3) < 0.005
    assert not np.array_equal(du, dd)
    assert abs(np.corrcoef(du, dd)[0, 1]) < 0.05
    up2, _ = make_scenario("jittery-300", seed=3, mode="datagram")
    np.testing.assert_array_equal(delays_of(up2, TIMES[:5000]), du)
    up3, _ = make_scenario("jittery-300", seed=4, mode="datagram")
    assert not np.array_equal(delays_of(up3, TIMES[:5000]), du)


def test_scenario_loss_and_mode():
    up, down = make_scenario("washington-london", loss=0.2, mode="datagram", seed=2)
    assert measure(up, TIMES[:5000]).loss_rate == pytest.approx(0.2, abs=0.02)
    up, _ = make_scenario("washington-london", loss=GilbertElliott(0.01, 0.5), seed=2)
    assert up.mode == "stream" and up.rto == pytest.approx(0.2)
    s = measure(up, TIMES[:5000])
    assert s.loss_rate == 0.0 and s.reordered == 0 and s.max >= 0.2  # retransmitted
    assert make_scenario("sydney-sao-paulo")[0].rto == pytest.approx(0.328 + 0.016)
