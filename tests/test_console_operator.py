"""The console's pieces without a browser: the page's points resampled to the bank's rate, bad
strokes refused, a page that goes away, the forward link in front of the Remote's sender."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from teleseg.console.operator import (
    MIN_SAMPLES,
    BrowserOperator,
    BrowserStroke,
    OperatorGone,
    StrokeRefused,
    bank_frame,
)


def curve(t):
    return np.stack([5 * np.sin(2 * t), 3 * t - 4], -1)


def test_resampled_at_the_bank_rate_as_replay_does():
    """Irregular points (a browser's coalesced events) resampled at k dt: positions equal the
    interpolation of the points, velocities np.gradient's of the grid (as a replayed
    demonstration's); the last sample at the pen-up."""
    rng = np.random.default_rng(3)
    dt = 1 / 60
    t = np.cumsum(rng.uniform(0.002, 0.02, 180))
    t = np.concatenate([[0.0], t])
    p = curve(t)
    st = BrowserStroke(p[0], dt)
    for i in range(1, len(t) - 1, 7):  # batches, as the page sends them
        st.feed([(t[j], *p[j]) for j in range(i, min(i + 7, len(t) - 1))])
    st.pen_up(t[-1], *p[-1])
    out = list(st.samples())
    ts = np.array([o[0] for o in out])
    pos = np.array([o[1] for o in out])
    vel = np.array([o[2] for o in out])
    n = int(round(t[-1] / dt)) + 1
    assert len(out) == n and np.allclose(ts, np.arange(n) * dt)
    ref = np.stack([np.interp(ts, t, p[:, j]) for j in range(2)], -1)
    assert np.allclose(pos, ref)
    assert np.allclose(vel, np.gradient(ref, dt, axis=0))
    assert np.allclose(st.positions, pos)


def test_samples_come_while_the_pen_moves():
    """A sample is yielded as soon as the points after it came (not at the pen-up)."""
    dt = 0.01
    st = BrowserStroke((0.0, 0.0), dt)
    got = []

    def consume():
        for s in st.samples():
            got.append(s[0])

    th = threading.Thread(target=consume)
    th.start()
    st.feed([(k * 0.005, k * 0.1, 0.0) for k in range(1, 60)])  # up to 0.295 s
    time.sleep(0.3)
    assert len(got) >= 25  # samples up to ~0.28 s are known; the rest waits
    st.pen_up(0.3, 6.0, 0.0)
    th.join(timeout=5)
    assert got[-1] == pytest.approx(0.3)


def test_bad_strokes_refused():
    st = BrowserStroke((0.0, 0.0), 0.01)
    st.pen_up((MIN_SAMPLES - 3) * 0.01, 1.0, 1.0)
    with pytest.raises(StrokeRefused, match="too short"):
        list(st.samples())
    st = BrowserStroke((0.0, 0.0), 0.01)
    st.feed([(0.05, float("nan"), 0.0)])
    with pytest.raises(StrokeRefused, match="finite"):
        list(st.samples())
    with pytest.raises(StrokeRefused):
        BrowserStroke((float("inf"), 0.0), 0.01)


def test_a_page_that_goes_away_ends_the_stroke_without_a_pen_up():
    st = BrowserStroke((0.0, 0.0), 0.01)
    st.feed([(k * 0.01, 0.1 * k, 0.0) for k in range(1, 30)])
    st.abandon()
    it = st.samples()
    with pytest.raises(OperatorGone):
        for _ in it:
            pass


def test_points_clamped_to_the_frame_and_strokes_in_order():
    op = BrowserOperator(0.01, frame=(-10, -10, 10, 10))
    st = op.begin(30.0, -40.0, label="A")
    assert np.allclose(st.start, (10, -10)) and st.label == "A"
    assert op.next_stroke(threading.Event()) is st
    stop = threading.Event()
    stop.set()
    assert op.next_stroke(stop) is None


def test_bank_frame_inside_the_workspace(small_bank):
    x0, y0, x1, y1 = bank_frame(small_bank)
    means = np.asarray(small_bank.gmm.means)[..., :2].reshape(-1, 2)
    assert x0 < means[:, 0].min() and x1 > means[:, 0].max()
    assert y0 < means[:, 1].min() and y1 > means[:, 1].max()
    assert -11.5 <= x0 and x1 <= 11.5 and -11.5 <= y0 and y1 <= 11.5


def test_forward_link_holds_commands_not_starts():
    """The scenario's forward link in the console: samples are put when the link says they
    arrive (their send time unchanged), start and heartbeats at once."""
    from teleseg.console.server import ForwardLink
    from teleseg.net.scenarios import make_scenario
    from teleseg.protocols.messages import Message
    from teleseg.sim.clock import WallClock

    clock = WallClock(origin=0.0)
    got = []
    fl = ForwardLink(lambda m: got.append((clock.now(), m)), clock)
    try:
        fwd, _ = make_scenario("paper-0.2", seed=1)
        fl.use(fwd)
        t = clock.now()
        fl(Message("sample", 1, t, t_op=0.0, position=(0.0, 0.0), velocity=(0.0, 0.0)))
        fl(Message("start", 2, t, position=(0.0, 0.0), stroke=1))
        time.sleep(0.4)
    finally:
        fl.close()
    kinds = [m.kind for _, m in got]
    assert kinds == ["start", "sample"]
    (t_start, _), (t_sample, m) = got
    assert t_start - t < 0.1
    assert 0.19 < t_sample - t < 0.35 and m.send_time == t


def test_takes_checked_with_a_clear_message(small_bank, tmp_path):
    """Record mode: a single point, a too-fast or too-slow take, a short path, too few
    takes, a label of the bank or a bad name are refused saying so; good takes are written in
    the folder format and read back by its loader."""
    from teleseg.console.teach import (
        MIN_TAKES,
        TakeError,
        check_label,
        check_take,
        check_takes,
        save_takes,
    )
    from teleseg.data.folder import load_folder, read_csv_demo

    pace = (small_bank.data["n_samples"] - 1) * small_bank.dt
    t = np.linspace(0, pace, 150)
    good = np.column_stack([t, curve(t)])
    with pytest.raises(TakeError, match="single point"):
        check_take([[0, 1, 1], [0.5, 1, 1]], small_bank)
    with pytest.raises(TakeError, match="single point"):
        check_take([[0, 1, 1]], small_bank)
    with pytest.raises(TakeError, match="too short"):
        check_take(good * [0.3, 1, 1], small_bank)
    with pytest.raises(TakeError, match="too slow"):
        check_take(good * [3, 1, 1], small_bank)
    with pytest.raises(TakeError, match="path"):
        check_take(np.column_stack([t, 0.001 * curve(t)]), small_bank)
    with pytest.raises(TakeError, match="finite"):
        check_take([[0, float("nan"), 1], [1, 2, 2]], small_bank)
    with pytest.raises(TakeError, match="in the bank"):
        check_label(small_bank.labels[0], small_bank)
    with pytest.raises(TakeError, match="letters, digits"):
        check_label("../x", small_bank)
    takes = [check_take(good + [0, 0.1 * i, 0], small_bank) for i in range(MIN_TAKES)]
    with pytest.raises(TakeError, match="too few"):
        check_takes(takes[:-1], small_bank)
    check_takes(takes, small_bank)
    files = save_takes(tmp_path, "7", takes)
    assert len(files) == MIN_TAKES
    raw = read_csv_demo(tmp_path / "7" / next(iter(files)))
    assert raw.pen.all() and np.allclose(raw.t, t, atol=1e-4)
    ds = load_folder(tmp_path, n_samples=50)
    assert ds.labels == ["7"] and ds["7"].n_demos == MIN_TAKES
