"""The library in ten lines (issue 12, section 3): ``teleseg.train``, ``teleseg.Recognizer``,
``teleseg.Synthesizer``, on the same models and code paths as the Remote and the Edge."""

from __future__ import annotations

import numpy as np
import pytest

import teleseg
from teleseg.data.features import features
from teleseg.recognition import LetterFilter, recognize_batch


@pytest.fixture
def data(clos_data):
    return clos_data


@pytest.fixture
def bank(clos_bank):
    return clos_bank


def test_train_calibrates_by_default(data, bank):
    assert bank.labels == ("C", "L", "O", "S") and bank.data["n_demos"]["C"] == 6
    assert bank.calibration and bank.temperature > 1.0  # calibrated: tempered posteriors
    raw = teleseg.train(data, n_train=6, n_states=6, calibrate=False)
    assert not raw.calibration and raw.temperature == 1.0
    with pytest.raises(ValueError, match="Q"):
        teleseg.train(data, letters="CQ")


def test_train_2dletters_falls_back_to_the_generator(monkeypatch, tmp_path):
    monkeypatch.setenv("TELESEG_DATA", str(tmp_path))  # no letter files there
    with pytest.warns(UserWarning, match="generator"):
        b = teleseg.train("2dletters", letters="IL", n_train=4, n_states=4, calibrate=False)
    assert b.labels == ("I", "L") and b.data["spec"] == "generated"


def test_update_differentiates_like_training_and_matches_the_filter(data, bank):
    """Sample by sample, the recognizer sees exactly the features the models were trained on
    (central differences, one-sided at the ends) and reports what the batch filter does."""
    pos = data["S"].pos[7]  # held out
    T = len(pos)
    want = recognize_batch(bank.recognition_hsmm(), features(pos, bank.dt, bank.kinds),
                           temperature=bank.temperature, dof=bank.dof)
    rec = teleseg.Recognizer(bank)
    got = [rec.update(x, y, k * bank.dt) for k, (x, y) in enumerate(pos)]
    assert got[0] is None
    got = got[1:] + [rec.end()]
    assert [r.index for r in got] == list(range(T))
    np.testing.assert_allclose([r.t for r in got], np.arange(T) * bank.dt)
    for k in (0, 1, T // 2, T - 1):
        r = got[k]
        top = int(np.argmax(want.posterior[k]))
        assert r.letter == bank.labels[top]
        assert r.posterior == pytest.approx(want.posterior[k, top], rel=1e-9)
        assert r.segment == want.state[k, top]
        assert sum(r.posteriors.values()) == pytest.approx(1.0)
    assert got[-1].letter == "S"
    assert rec.update(*pos[0], 0.0) is None  # after end(): a new letter


def test_uneven_sample_times_use_np_gradients_formula(bank):
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.5, 1.5, 30)) * bank.dt
    pos = np.column_stack([np.sin(t * 3), np.cos(t * 2)]) * 5
    feat = np.concatenate([pos, np.gradient(pos, t, axis=0)], axis=1)
    f = LetterFilter.from_bank(bank)
    rec = teleseg.Recognizer(bank)
    for k in range(30):
        r = rec.update(*pos[k], t[k])
        if k:
            want = f.update(feat[k - 1])
            assert r.posteriors[bank.labels[0]] == pytest.approx(want.posterior[0], rel=1e-9)


def test_the_recognizers_features_are_numpys_pair_arithmetic_to_the_bit(bank):
    """The recognizer differentiates in floats, coordinate by coordinate: the features it
    feeds the filter are, to the bit, the same formulas on numpy pairs (one-sided at the
    first sample and at end(), np.gradient's central form between, uneven times)."""
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.5, 1.5, 25)) * bank.dt
    pos = np.column_stack([np.sin(t * 3), np.cos(t * 2)]) * 5 + rng.normal(size=(25, 2))
    rec = teleseg.Recognizer(bank)
    fed = []
    update = rec.filter.update
    rec.filter.update = lambda x: fed.append(np.array(x)) or update(x)
    for k in range(25):
        rec.update(*pos[k], t[k])
    rec.end()
    want = [(pos[1] - pos[0]) / (t[1] - t[0])]
    for k in range(1, 24):
        h1, h2 = t[k] - t[k - 1], t[k + 1] - t[k]
        want.append((h1 ** 2 * pos[k + 1] - h2 ** 2 * pos[k - 1] + (h2 ** 2 - h1 ** 2) * pos[k])
                    / (h1 * h2 * (h1 + h2)))
    want.append((pos[24] - pos[23]) / (t[24] - t[23]))
    assert len(fed) == 25
    for k in range(25):
        assert np.array_equal(fed[k], np.concatenate([pos[k], want[k]])), k


def test_bad_samples_are_refused(bank):
    rec = teleseg.Recognizer(bank)
    rec.update(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="increase"):
        rec.update(1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        rec.update(float("nan"), 0.0, 1.0)
    with pytest.raises(ValueError, match="noise_cm"):
        teleseg.Recognizer(bank, noise_cm=-1)


def test_synthesizer_finishes_the_letter_from_the_robot(data, bank):
    from teleseg.synthesis import synthesize_fast

    pos = data["L"].pos[6]
    rec = teleseg.Recognizer(bank)
    for k, (x, y) in enumerate(pos[:40]):
        r = rec.update(x, y, k * bank.dt)
    assert r.letter == "L"
    robot = pos[38] + [0.3, -0.2]  # the robot, a little off the operator's path
    plan = teleseg.Synthesizer(bank).finish(rec, position=robot)
    i = bank.index("L")
    want = synthesize_fast(rec.filter.params[i], rec.filter.alpha()[i],
                           np.concatenate([robot, [0, 0]]), bank.dt, speedup=2.0,
                           kinds=bank.kinds)
    np.testing.assert_array_equal(plan.positions, want.positions)
    np.testing.assert_allclose(plan.positions[0], robot)
    end = bank.hsmm[i].means[-1, :2]  # where L ends: its last state
    assert np.linalg.norm(plan.positions[-1] - end) < 2.0
    assert np.linalg.norm(plan.positions[-1] - pos[-1]) < 3.0  # and near this L's own end
    # the remaining 60 % of the letter, at 2x: about 30 samples
    assert 15 <= len(plan.positions) <= 45
    slow = teleseg.Synthesizer(bank, limits=teleseg.Limits(v_max=5.0, a_max=50.0))
    capped = slow.finish(rec, position=robot)
    assert capped.speedup < 2.0  # the fastest the limits allow
    assert np.linalg.norm(capped.velocities, axis=1).max() <= 5.0 + 1e-9
    whole = teleseg.Synthesizer(bank).finish(letter="O")  # from the letter's start, at rest
    assert len(whole.positions) > len(plan.positions)
    with pytest.raises(ValueError, match="speedup"):
        teleseg.Synthesizer(bank, speedup=0.5)
    with pytest.raises(ValueError, match="which letter"):
        teleseg.Synthesizer(bank).finish(teleseg.Recognizer(bank))


def test_recognizer_and_synthesizer_compose_at_another_tempo(data, bank):
    pos = data["C"].pos[7]
    rec = teleseg.Recognizer(bank, tempo=0.8)
    for k, (x, y) in enumerate(pos[:50]):
        rec.update(x, y, k * bank.dt)
    plan = teleseg.Synthesizer(bank).finish(rec, position=pos[48])
    assert np.all(np.isfinite(plan.positions))


def test_save_and_load_round_trip(bank, tmp_path):
    sha = teleseg.save(bank, tmp_path / "b.tsb")
    again = teleseg.load(tmp_path / "b.tsb")
    assert again.content_hash == sha and again.labels == bank.labels
