"""The operator's tempo from finished letters, and the Remote that recognizes at that tempo."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.data.features import retimed
from teleseg.protocols import PROTOCOLS
from teleseg.recognition import TempoTracker
from teleseg.recognition.tempo import TEMPO_STEP


def test_tracker_measures_the_ratio_of_expected_to_drawn_length():
    tr = TempoTracker([200.0, 100.0])
    assert tr.tempo == 1.0
    assert tr.observe(0, 200) == 1.0  # at the demonstrations' speed: exactly 1, no rebuild
    assert tr.observe(1, 101) == 1.0  # within half a grid step of 1
    tr.reset()
    s = tr.observe(0, 160)  # a quarter faster
    assert abs(np.log(s / 1.25)) <= 0.5 * np.log1p(TEMPO_STEP) + 1e-12
    assert np.isclose(np.log(s) / np.log1p(TEMPO_STEP), round(np.log(s) / np.log1p(TEMPO_STEP)))
    assert TempoTracker([200.0], step=0).observe(0, 160) == pytest.approx(1.25)


def test_tracker_median_ignores_one_wrong_letter_and_follows_a_new_speed():
    tr = TempoTracker([200.0, 100.0], step=0)
    for _ in range(3):
        tr.observe(0, 160)
    tr.observe(1, 160)  # a 100-sample letter taken for the 200-sample one: 0.625
    assert tr.tempo == pytest.approx(1.25)
    for _ in range(3):
        tr.observe(0, 250)  # the operator slows down to 0.8: the window of 5 follows
    assert tr.tempo == pytest.approx(0.8)
    before = tr.tempo
    tr.observe(0, 2000)  # abandoned or paused: not a tempo, not counted
    assert tr.tempo == before and len(tr.measurements) == 5
    tr.reset()
    assert tr.tempo == 1.0 and tr.measurements == ()


def test_tracker_refuses_bad_input():
    for bad in ([], [0.0], [np.nan], [[1.0]]):
        with pytest.raises(ValueError, match="expected lengths"):
            TempoTracker(bad)
    with pytest.raises(ValueError, match="window"):
        TempoTracker([1.0], window=0)
    with pytest.raises(ValueError, match="step"):
        TempoTracker([1.0], step=1.5)
    with pytest.raises(ValueError, match="bounds"):
        TempoTracker([1.0], bounds=(1.5, 2.0))
    tr = TempoTracker([100.0])
    with pytest.raises(ValueError, match="letter must be an index"):
        tr.observe(1, 100)
    with pytest.raises(ValueError, match="positive number of samples"):
        tr.observe(0, 0)
    assert tr.measurements == ()  # refused input changes nothing


def _draw(remote, pos, dt):
    """One letter through a Remote, from its reset to its end."""
    vel = np.gradient(pos, dt, axis=0)
    remote.reset()
    for t in range(len(pos)):
        remote.on_sample(t * dt, pos[t], vel[t])
    remote.on_end((len(pos) - 1) * dt, pos[-1])


def test_remote_recognizes_the_next_letter_at_the_operators_tempo(small_bank, small_data):
    """An operator a quarter faster than the demonstrations: after one letter the Remote
    filters with the models of that tempo, and they explain the next letter far better than
    the demonstrations' tempo does."""
    dt = small_bank.dt
    fast = {L: retimed(small_data[L].pos, 1.25) for L in ("B", "P")}
    adapt = PROTOCOLS["direct"](small_bank)
    fixed = PROTOCOLS["direct"](small_bank, adapt_tempo=False)
    for r in (adapt, fixed):
        _draw(r, fast["B"][0], dt)
        r.reset()
    assert abs(np.log(adapt.filter.tempo / 1.25)) <= 0.5 * np.log1p(TEMPO_STEP) + 0.02
    assert fixed.filter.tempo == 1.0 and fixed.tempo is None
    i = small_bank.index("P")
    lls = {}
    for name, r in (("adapt", adapt), ("fixed", fixed)):
        x = fast["P"][1]
        vel = np.gradient(x, dt, axis=0)
        for t in range(len(x)):
            step = r.observe(t * dt, x[t], vel[t])
        lls[name] = step.log_likelihood[i]
        assert small_bank.labels[int(step.top)] == "P"
    assert lls["adapt"] > lls["fixed"] + 10.0


def test_remote_at_the_demonstrations_speed_keeps_its_filter(small_bank, small_data):
    r = PROTOCOLS["direct"](small_bank)
    f = r.filter
    for L in ("A", "O"):
        _draw(r, small_data[L].pos[0], small_bank.dt)
    r.reset()
    assert r.filter is f and r.filter.tempo == 1.0
    assert len(r.tempo.measurements) == 2
    r.on_end(1.0)  # a repeated end report is not a second letter
    assert len(r.tempo.measurements) == 2
