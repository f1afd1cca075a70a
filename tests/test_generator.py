"""Tests of the embedded letter generator (teleseg.data.generator)."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.data.dataset import DataError, Dataset, Demos
from teleseg.data.generator import (
    LETTERS,
    _build,
    _joint_turns,
    generate_dataset,
    generate_letter,
    template,
)

CORNER_LETTERS = ("A", "M", "N", "V", "W", "Z")


def speed(pos: np.ndarray, dt: float) -> np.ndarray:
    return np.linalg.norm(np.gradient(pos, dt, axis=-2), axis=-1)


@pytest.fixture(scope="module")
def data() -> Dataset:
    return generate_dataset(n_demos=10, seed=0)


def test_letters_constant():
    assert LETTERS == tuple("ABCDEFGHIJKLMNOPQRSTUVWXYZ")


@pytest.mark.parametrize("letter", LETTERS)
def test_template_shape_units_and_box(letter):
    t = template(letter)
    assert t.ndim == 2 and t.shape[1] == 2 and t.shape[0] > 100
    assert np.all(np.isfinite(t))
    assert np.abs(t[:, 0]).max() <= 8.0 + 1e-9
    assert np.abs(t[:, 1]).max() <= 9.0 + 1e-9
    # one continuous stroke: no jumps between consecutive dense points
    assert np.linalg.norm(np.diff(t, axis=0), axis=1).max() < 0.1
    # the letter is big: spans most of the box in height
    assert np.ptp(t[:, 1]) > 12.0
    # a copy: editing it does not change the generator
    t[:] = 0.0
    assert np.abs(template(letter)).max() > 1.0


@pytest.mark.parametrize("letter", LETTERS)
def test_template_joints_are_smooth_or_clear_corners(letter):
    for turn in _joint_turns(letter):
        assert turn < 5.0 or turn > 35.0, f"{letter}: ambiguous joint turning {turn:.1f} deg"


def test_expected_corners():
    n_stops = {L: len(_build(L)[1]) for L in LETTERS}
    assert n_stops["O"] == n_stops["C"] == n_stops["S"] == n_stops["I"] == 2
    assert n_stops["A"] == 5 and n_stops["V"] == 3 and n_stops["W"] == 5


def test_shapes_dt_sources(data):
    assert data.name == "generated"
    assert data.labels == list(LETTERS)
    assert data.dt == 0.01
    for L in LETTERS:
        d = data[L]
        assert isinstance(d, Demos) and d.label == L
        assert d.pos.shape == (10, 200, 2)
        assert d.sources == tuple(f"generator:{L}:seed0#{i}" for i in range(10))
        assert d.pen is None


def test_custom_sizes():
    d = generate_letter("K", n_demos=3, n_samples=57, dt=1 / 60, seed=5)
    assert d.pos.shape == (3, 57, 2)
    assert d.dt == pytest.approx(1 / 60)
    assert d.sources[2] == "generator:K:seed5#2"
    d2 = generate_letter("K", n_demos=1, n_samples=2)
    assert d2.pos.shape == (1, 2, 2)


def test_subset_of_letters():
    ds = generate_dataset("ZAZ", n_demos=2, seed=1)
    assert ds.labels == ["A", "Z"]
    np.testing.assert_array_equal(ds["A"].pos, generate_letter("A", 2, seed=1).pos)


def test_positions_finite_and_bounded():
    ds = generate_dataset(n_demos=20, seed=123)
    for L in ds:
        pos = ds[L].pos
        assert np.all(np.isfinite(pos))
        assert np.abs(pos).max() <= 12.0, L


def test_deterministic_for_a_seed():
    a = generate_letter("R", n_demos=4, seed=7)
    b = generate_letter("R", n_demos=4, seed=7)
    np.testing.assert_array_equal(a.pos, b.pos)
    assert a.sources == b.sources


def test_different_seeds_and_demos_differ():
    a = generate_letter("R", n_demos=4, seed=7).pos
    b = generate_letter("R", n_demos=4, seed=8).pos
    assert np.abs(a - b).max() > 0.5
    # demonstrations within one call differ from each other
    assert np.abs(a[0] - a[1]).max() > 0.5


def test_letters_get_unrelated_noise_with_same_seed(data):
    # the same seed must not give every letter the same affine / jitter draw: compare the
    # displacement of each letter's start point from its template start
    starts = np.stack([data[L].pos[:, 0] - template(L)[0] for L in ("I", "L")])
    assert np.abs(starts[0] - starts[1]).max() > 0.1


def test_first_demos_do_not_depend_on_n_demos():
    a = generate_letter("S", n_demos=3, seed=2).pos
    b = generate_letter("S", n_demos=6, seed=2).pos
    np.testing.assert_array_equal(a, b[:3])


def test_stroke_follows_template_roughly(data):
    # each demo starts near the template start and ends near the template end
    for L in LETTERS:
        t = template(L)
        pos = data[L].pos
        assert np.linalg.norm(pos[:, 0] - t[0], axis=1).max() < 4.0
        assert np.linalg.norm(pos[:, -1] - t[-1], axis=1).max() < 4.0


def test_speed_bell_shaped_and_at_rest_at_ends(data):
    for L in LETTERS:
        d = data[L]
        v = speed(d.pos, d.dt)
        peak = v.max(axis=1)
        assert np.all(peak > 5.0), L  # it moves: several cm/s
        assert np.all(v[:, 0] < 0.02 * peak), L
        assert np.all(v[:, -1] < 0.02 * peak), L
        # bell shape at the start: the speed keeps growing over the first few samples
        assert np.all(np.diff(v[:, :4], axis=1) > 0), L
        assert np.all(np.diff(v[:, -4:], axis=1) < 0), L


def interior_dips(v: np.ndarray, frac: float = 0.1) -> list[np.ndarray]:
    """Runs of samples with speed below ``frac`` of the peak, not touching either end.

    Each run lies between faster samples, so it holds a local minimum (a plateau when the pen
    rests at a corner for a few samples).
    """
    low = np.concatenate([[False], v < frac * v.max(), [False]])
    edges = np.flatnonzero(np.diff(low.astype(int)))
    runs = [np.arange(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True)]
    return [r for r in runs if r[0] > 0 and r[-1] < len(v) - 1]


@pytest.mark.parametrize("letter", CORNER_LETTERS)
def test_stationary_points_at_corners(letter):
    d = generate_letter(letter, n_demos=8, seed=11)
    n_corners = len(_build(letter)[1]) - 2
    assert n_corners >= 1
    for vi in speed(d.pos, d.dt):
        dips = interior_dips(vi, 0.1)
        assert len(dips) == n_corners, letter
        # close to zero, not just slow
        assert all(vi[r].min() < 0.02 * vi.max() for r in dips), letter


def test_smooth_letter_has_no_interior_stop():
    d = generate_letter("O", n_demos=5, seed=3)
    v = speed(d.pos, d.dt)
    inner = v[:, 20:-20]
    assert np.all(inner.min(axis=1) > 0.1 * v.max(axis=1))


def test_letters_are_distinguishable(data):
    # nearest class mean on time-aligned positions, trained on seed 0, tested on seed 1
    means = np.stack([data[L].pos.reshape(data[L].n_demos, -1).mean(axis=0) for L in LETTERS])
    test = generate_dataset(n_demos=10, seed=1)
    correct = total = 0
    for k, L in enumerate(LETTERS):
        x = test[L].pos.reshape(test[L].n_demos, -1)
        dist = ((x[:, None, :] - means[None]) ** 2).sum(axis=-1)
        correct += int(np.sum(dist.argmin(axis=1) == k))
        total += len(x)
    assert correct / total >= 0.95


def test_demos_vary_in_shape_and_timing():
    d = generate_letter("L", n_demos=10, seed=4)
    # sample index of the corner (speed minimum in the middle) varies across demos
    v = speed(d.pos, d.dt)
    corner_idx = np.argmin(v[:, 30:-30], axis=1)
    assert np.ptp(corner_idx) >= 3
    # but all demos are the same letter: mean distance to the mean demo is a few cm at most
    mean = d.pos.mean(axis=0)
    assert np.linalg.norm(d.pos - mean, axis=-1).mean() < 3.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"letter": "a"}, "unknown letter"),
        ({"letter": "AB"}, "unknown letter"),
        ({"letter": 3}, "unknown letter"),
        ({"letter": "A", "n_demos": 0}, "n_demos"),
        ({"letter": "A", "n_demos": 2.5}, "n_demos"),
        ({"letter": "A", "n_samples": 1}, "n_samples"),
        ({"letter": "A", "dt": 0.0}, "dt"),
        ({"letter": "A", "dt": -0.01}, "dt"),
        ({"letter": "A", "dt": float("nan")}, "dt"),
        ({"letter": "A", "seed": -1}, "seed"),
    ],
)
def test_bad_arguments_generate_letter(kwargs, match):
    with pytest.raises(DataError, match=match):
        generate_letter(**kwargs)


def test_bad_arguments_template_and_dataset():
    with pytest.raises(DataError, match="unknown letter"):
        template("?")
    with pytest.raises(DataError, match="unknown letter"):
        generate_dataset(["A", "Ä"])
    with pytest.raises(DataError, match="empty"):
        generate_dataset([])
    with pytest.raises(DataError, match="n_demos"):
        generate_dataset(n_demos=0)
    with pytest.raises(DataError, match="dt"):
        generate_dataset("A", dt=0)
