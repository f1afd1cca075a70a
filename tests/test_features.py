"""Feature helpers: replaying a motion at another speed."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.data.features import features, retimed, tempo_factors


def test_retimed_replays_the_same_path_faster_or_slower():
    t = np.linspace(0.0, 1.0, 200)
    pos = np.stack([np.cos(3 * t), t ** 2], -1)[None]  # (1, 200, 2)
    fast = retimed(pos, 1.25)
    assert fast.shape == (1, 160, 2)
    np.testing.assert_allclose(fast[0, [0, -1]], pos[0, [0, -1]])  # same start and end
    tf = np.linspace(0.0, 1.0, 160)
    np.testing.assert_allclose(fast[0], np.stack([np.cos(3 * tf), tf ** 2], -1), atol=1e-4)
    assert retimed(pos, 0.8).shape == (1, 250, 2)
    np.testing.assert_array_equal(retimed(pos, 1.0), pos)
    batch = np.stack([pos[0], pos[0][::-1]])  # (2, 200, 2): each row retimed alike
    np.testing.assert_array_equal(retimed(batch, 1.25)[1], retimed(pos[:, ::-1], 1.25)[0])
    slow = features(retimed(pos, 0.5), 0.01)
    np.testing.assert_allclose(np.abs(slow[0, 50:-50, 2:]).max(),
                               np.abs(features(pos, 0.01)[0, 25:-25, 2:]).max() / 2, rtol=0.02)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="tempo must be a positive number"):
            retimed(pos, bad)


def test_tempo_factors_turn_features_into_those_of_the_retimed_motion():
    t = np.linspace(0, 2 * np.pi, 401)
    pos = np.stack([np.cos(t), np.sin(2 * t)], -1)[None] * 5.0
    kinds = ("pos", "vel", "acc")
    f = tempo_factors(kinds, 2, 1.25)
    np.testing.assert_array_equal(f, [1, 1, 1.25, 1.25, 1.5625, 1.5625])
    slow = features(pos, 0.01, kinds)[0]
    fast = features(retimed(pos, 1.25), 0.01, kinds)[0]  # 321 samples: every 4th is slow's 5th
    want = (slow[::5] * f)[2:-2]  # not the ends: one-sided differences there
    err = np.abs(fast[::4][2:-2] - want).max(0) / np.abs(want).max(0)
    assert np.all(err[:4] < 1e-3)  # positions and velocities
    assert np.all(err[4:] < 0.05)  # accelerations: linear interpolation has kinks
    for bad in (0.0, np.nan, -2.0):
        with pytest.raises(ValueError, match="tempo must be a positive number"):
            tempo_factors(kinds, 2, bad)
    with pytest.raises(ValueError, match="feature kinds"):
        tempo_factors(("jerk",), 2, 1.0)
