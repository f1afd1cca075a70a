"""Tests of the stationary-point segmentation (paper section 5.1, eqs. 5-7)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
try:
    import teleseg  # noqa: F401
except ImportError:  # not installed: use the src layout directly
    sys.path.insert(0, str(ROOT / "src"))

from teleseg.models.segments import (  # noqa: E402
    SegmentModel,
    assign_waypoint,
    fit_segments,
    segment_of,
    stationarity,
    stationary_events,
    stationary_runs,
)

DT = 0.01


def min_jerk(corners, durations) -> np.ndarray:
    """Minimum-jerk pieces between ``corners`` (zero velocity/acceleration at each corner).

    Piece ``i`` takes ``durations[i]`` steps; corner ``i`` is at sample ``sum(durations[:i])``.
    Returns shape (sum(durations) + 1, n_dims).
    """
    corners = np.asarray(corners, dtype=float)
    out = [corners[:1]]
    for c0, c1, d in zip(corners[:-1], corners[1:], durations, strict=True):
        s = np.arange(1, d + 1) / d
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        out.append(c0 + (c1 - c0) * blend[:, None])
    return np.concatenate(out)


def retime(traj: np.ndarray, n: int) -> np.ndarray:
    """Linearly resample a (L, n_dims) trajectory to ``n`` samples."""
    src = np.linspace(0, 1, len(traj))
    dst = np.linspace(0, 1, n)
    return np.column_stack([np.interp(dst, src, traj[:, d]) for d in range(traj.shape[1])])


CORNERS = np.array([[0.0, 0.0], [4.0, 10.0], [8.0, 0.0], [2.0, 4.0], [7.0, 4.0]])  # an "A"
DURS = [60, 45, 50, 40]


def synthetic_demos(n_demos=5, jitter=3, seed=1):
    """Demos through CORNERS with per-demo durations DURS + U{-jitter..jitter}, padded to 300."""
    rng = np.random.default_rng(seed)
    demos, true = [], []
    n = 300
    for _ in range(n_demos):
        d = np.array(DURS) + rng.integers(-jitter, jitter + 1, len(DURS))
        lead = n - 1 - d.sum()  # rest at the end so every demo has n samples
        traj = min_jerk(CORNERS, d)
        traj = np.concatenate([traj, np.repeat(traj[-1:], lead, axis=0)])
        demos.append(traj)
        true.append(np.concatenate([[0], np.cumsum(d)]))
    return np.stack(demos), np.array(true)


# ---------------------------------------------------------------- synthetic: corners and durations

def test_events_at_the_corners():
    traj = min_jerk(CORNERS, DURS)
    H = stationarity(traj[None], DT)
    ev = stationary_events(H)[0]
    corners_t = np.concatenate([[0], np.cumsum(DURS)])
    assert len(ev) == len(CORNERS)
    assert np.all(np.abs(ev - corners_t) <= 1)
    runs = stationary_runs(H)[0]
    assert len(runs) == len(CORNERS)
    assert runs[0, 0] == 0 and runs[-1, 1] == len(traj) - 1


def test_fit_recovers_corners_and_durations():
    pos = np.stack([min_jerk(CORNERS, DURS)] * 3)
    m = fit_segments(pos, DT)
    assert isinstance(m, SegmentModel)
    assert m.n_clusters == 5 and m.n_segments == 4
    assert m.waypoints.shape == (5, 2)
    assert m.boundaries.shape == (3, 5)
    assert m.durations.shape == (4,)
    np.testing.assert_allclose(m.waypoints, CORNERS, atol=0.05)
    assert np.all(np.abs(m.durations - np.array(DURS)) <= 2)
    assert len(m.templates) == 4
    for tpl, d, c0, c1 in zip(m.templates, m.durations, CORNERS[:-1], CORNERS[1:], strict=True):
        assert tpl.shape == (d + 1, 2)
        np.testing.assert_allclose(tpl[0], c0, atol=0.05)
        np.testing.assert_allclose(tpl[-1], c1, atol=0.05)
    assert m.dt == DT and m.n_samples == pos.shape[1]


def test_varying_timing_median_durations():
    pos, true = synthetic_demos()
    m = fit_segments(pos, DT)
    # the last corner is followed by a rest up to the end: it is the end stop, so K = 5
    assert m.n_clusters == 5
    assert np.all(np.abs(m.boundaries[:, :4] - true[:, :4]) <= 2)
    assert np.all(m.boundaries[:, 4] == pos.shape[1] - 1)
    true_d = np.median(np.diff(true, axis=1), axis=0)
    assert np.all(np.abs(m.durations[:3] - true_d[:3]) <= 2)
    # an explicit K overrides the automatic choice
    assert fit_segments(pos, DT, n_clusters=3).n_segments == 2


def test_demo_without_a_stop_falls_back_to_the_nearest_pass():
    # corner (4, 8) lies on the straight line (0, 8) -> (8, 8): the last demo passes it without
    # stopping; its boundary for that cluster must be the pass time (t = 70 by symmetry)
    c = np.array([[0, 0], [0, 8], [4, 8], [8, 8], [8, 0]], dtype=float)
    stop = min_jerk(c, [40, 30, 30, 40])
    through = min_jerk(c[[0, 1, 3, 4]], [40, 60, 40])
    pos = np.stack([stop, stop, stop, through])
    m = fit_segments(pos, DT)
    assert m.n_events.tolist() == [5, 5, 5, 4]
    assert m.n_clusters == 5
    np.testing.assert_array_equal(m.boundaries[0], [0, 40, 70, 100, 140])
    assert abs(m.boundaries[3, 2] - 70) <= 3
    np.testing.assert_array_equal(m.durations, [40, 30, 30, 40])


def test_seeded_and_deterministic():
    pos, _ = synthetic_demos(n_demos=4, jitter=5)
    a, b = fit_segments(pos, DT, seed=3), fit_segments(pos, DT, seed=3)
    np.testing.assert_array_equal(a.boundaries, b.boundaries)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)


def test_dt_does_not_change_the_segmentation():
    pos, _ = synthetic_demos(n_demos=3)
    a = fit_segments(pos, 0.01)
    b = fit_segments(pos, 1 / 60)
    np.testing.assert_array_equal(a.boundaries, b.boundaries)
    np.testing.assert_array_equal(a.durations, b.durations)
    assert b.dt == pytest.approx(1 / 60)


def test_clusters_follow_drawing_order():
    # the same corners visited in reverse: ids must follow time, so waypoints reverse too
    fwd = np.stack([min_jerk(CORNERS, DURS)] * 2)
    rev = np.stack([min_jerk(CORNERS[::-1], DURS[::-1])] * 2)
    mf, mr = fit_segments(fwd, DT), fit_segments(rev, DT)
    np.testing.assert_allclose(mf.waypoints, mr.waypoints[::-1], atol=0.05)
    assert np.all(np.diff(mf.boundaries, axis=1) > 0)
    assert np.all(np.diff(mf.nominal_boundaries) > 0)


def test_closed_loop_start_equals_end():
    # square that returns to its start ("O"-like): start and end must stay two clusters
    sq = np.array([[0, 0], [6, 0], [6, 6], [0, 6], [0, 0]], dtype=float)
    pos = np.stack([min_jerk(sq, [40, 40, 40, 40])] * 2)
    m = fit_segments(pos, DT)
    assert m.n_segments == 4
    assert m.boundaries[0, 0] == 0 and m.boundaries[0, -1] == pos.shape[1] - 1
    np.testing.assert_allclose(m.waypoints[0], m.waypoints[-1], atol=0.05)
    assert np.all(np.abs(m.durations - 40) <= 2)


def test_assign_waypoint_nearest_centroid():
    pos = np.stack([min_jerk(CORNERS, DURS)] * 2)
    m = fit_segments(pos, DT)
    for k, c in enumerate(m.waypoints):
        assert assign_waypoint(m, c + 0.3) == k
    rng = np.random.default_rng(0)
    for x in rng.uniform(-2, 12, size=(50, 2)):
        d = np.linalg.norm(m.waypoints - x, axis=1)
        assert assign_waypoint(m, x) == int(np.argmin(d))
    with pytest.raises(ValueError):
        assign_waypoint(m, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        assign_waypoint(m, [np.nan, 0.0])


def test_segment_of_uses_nominal_boundaries():
    pos = np.stack([min_jerk(CORNERS, DURS)] * 2)
    m = fit_segments(pos, DT)
    b = m.nominal_boundaries
    assert segment_of(m, 0) == 0
    assert segment_of(m, b[1] - 1) == 0
    assert segment_of(m, b[1]) == 1
    assert segment_of(m, b[3]) == 3
    assert segment_of(m, m.n_samples - 1) == m.n_segments - 1
    for bad in (-1, m.n_samples, 2.5):
        with pytest.raises(ValueError):
            segment_of(m, bad)


def test_template_kinds():
    pos, _ = synthetic_demos(n_demos=4)
    mean = fit_segments(pos, DT, template="mean")
    med = fit_segments(pos, DT, template="medoid")
    for a, b in zip(mean.templates, med.templates, strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a[[0, -1]], b[[0, -1]], atol=0.1)
    with pytest.raises(ValueError):
        fit_segments(pos, DT, template="nope")


# ---------------------------------------------------------------- property test

@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n_pieces=st.integers(1, 5),
       rates=st.lists(st.floats(8.0, 14.0), min_size=5, max_size=5),
       dx=st.lists(st.floats(3.0, 8.0), min_size=5, max_size=5),
       ys=st.lists(st.floats(-6.0, 6.0), min_size=6, max_size=6),
       n_demos=st.integers(1, 3))
def test_property_random_zigzags(n_pieces, rates, dx, ys, n_demos):
    """Random zig-zags: corners strictly increasing in x (>= 3 cm apart: distinct stops).

    Durations follow the piece length at 8..14 samples per cm (mean speeds within a factor 1.75
    of each other, like handwriting; at least 25 samples per piece). Stops between strokes of
    different speeds, which the global threshold alone misses, are caught as deep local dips of
    ``H`` (regression case below).
    """
    x = np.concatenate([[0.0], np.cumsum(dx[:n_pieces])])
    corners = np.column_stack([x, ys[:n_pieces + 1]])
    lengths = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    d = [max(25, int(round(l * r))) for l, r in zip(lengths, rates, strict=False)]
    pos = np.stack([min_jerk(corners, d)] * n_demos)
    m = fit_segments(pos, DT)
    assert m.n_segments == n_pieces
    true_b = np.concatenate([[0], np.cumsum(d)])
    assert np.all(np.abs(m.boundaries - true_b) <= 2)
    assert np.all(np.abs(m.durations - np.array(d)) <= 2)
    np.testing.assert_allclose(m.waypoints, corners, atol=0.1)
    # waypoints are in drawing order: each corner is assigned to its own id
    assert [assign_waypoint(m, c) for c in corners] == list(range(n_pieces + 1))


@pytest.mark.parametrize("corners, d", [
    ([[0, 0], [3, 4], [6, 0], [9, 1]], [70, 40, 25]),  # found by hypothesis in CI
    ([[0, 0], [3, 0], [6, 4], [9, -5]], [25, 40, 105]),  # found by a 400-example run
])
def test_stop_before_a_stroke_of_another_speed(corners, d):
    """The corner's H (0.37 in the first case) is above the global threshold 0.3, but it is a
    deep dip between two strokes: a stop."""
    corners = np.array(corners, float)
    m = fit_segments(np.stack([min_jerk(corners, d)]), DT)
    assert m.n_segments == 3
    np.testing.assert_allclose(m.durations, d, atol=2)


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("pos", [
    np.zeros((10, 2)),                      # 2-D
    np.zeros((1, 2, 10, 2)),                # 4-D
    np.zeros((2, 2, 2)),                    # too few samples
    np.zeros((0, 50, 2)),                   # no demos
])
def test_bad_shapes(pos):
    with pytest.raises(ValueError):
        fit_segments(pos, DT)


def test_nan_and_bad_parameters():
    pos = np.stack([min_jerk(CORNERS, DURS)] * 2)
    bad = pos.copy()
    bad[0, 10, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_segments(bad, DT)
    for kw in ({"dt": 0.0}, {"dt": -1.0}, {"dt": np.nan}):
        with pytest.raises(ValueError):
            fit_segments(pos, **kw)
    for kw in ({"n_clusters": 1}, {"n_clusters": 2.5}, {"n_clusters": 1000},
               {"threshold": 0.0}, {"threshold": np.nan}, {"merge_gap": -1},
               {"event_time": "late"}, {"min_travel": -1.0}, {"time_weight": -1.0}):
        with pytest.raises(ValueError):
            fit_segments(pos, DT, **kw)
    with pytest.raises(ValueError):
        stationary_events(np.array([0.0, np.nan, 0.0]))


# ---------------------------------------------------------------- real data: 2Dletters "A"

DATA = Path(os.environ.get("TELESEG_DATA", ROOT.parent / "shared" / "data" / "2Dletters"))
needs_data = pytest.mark.skipif(not (DATA / "A.mat").is_file(), reason=f"no 2Dletters at {DATA}")

PAPER_A = (63, 43, 81, 12)
FOUND_A = (49, 53, 46, 51)  # what the defaults give on the first 8 demos (see module docstring)


@pytest.fixture(scope="module")
def letter_a():
    from teleseg.data.letters2d import load_letter_file

    return load_letter_file(DATA / "A.mat")


@needs_data
def test_letter_a_four_segments(letter_a):
    pos = letter_a.pos[:8]
    m = fit_segments(pos, letter_a.dt)
    assert m.n_segments == 4
    # our durations: within 3 steps of (49, 53, 46, 51); NOT the paper's (63, 43, 81, 12)
    assert np.all(np.abs(m.durations - np.array(FOUND_A)) <= 3)
    assert abs(int(m.durations.sum()) - 199) <= 3
    # waypoints: start bottom left, apex top, bottom right, cross bar left, cross bar right
    w = m.waypoints
    assert w[0, 0] < -5 and w[0, 1] < -5
    assert w[1, 1] == w[:, 1].max()
    assert w[2, 0] > 4 and w[2, 1] < -4
    assert w[3, 0] < w[4, 0] and abs(w[3, 1] - w[4, 1]) < 1.0
    # robust to the threshold and to the sample rate
    for thr in (0.1, 0.2, 0.4):
        np.testing.assert_array_equal(fit_segments(pos, letter_a.dt, threshold=thr).durations,
                                      m.durations)
    np.testing.assert_array_equal(fit_segments(pos, 1 / 60).durations, m.durations)


@needs_data
def test_letter_a_paper_numbers_are_demo0_run_onsets(letter_a):
    """The paper's 63/43/81/12 = onsets of demo 0's stationary runs 0, 63, 106, 187, 199.

    Demo 0's runs start at 0, 63, 106, 150 and 187 (the last run is the final rest up to 199).
    Dropping the 150 stop (left end of the cross bar) and keeping the final rest as a segment
    gives 63, 43, 81, 12: the paper's numbers.
    """
    H = stationarity(letter_a.pos[:8], letter_a.dt)
    runs = stationary_runs(H)[0]
    onsets = runs[:, 0]
    assert len(runs) == 5 and runs[-1, 1] == 199
    paper_b = np.concatenate([[0], np.cumsum(PAPER_A)])  # 0, 63, 106, 187, 199
    ours = np.array([onsets[0], onsets[1], onsets[2], onsets[4], 199])
    assert np.all(np.abs(ours - paper_b) <= 1)
    assert abs(onsets[3] - 150) <= 2
