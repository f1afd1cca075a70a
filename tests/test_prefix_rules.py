"""Which letters share a beginning (protocols/prefix.py), against a sample-by-sample count
on the letters' nominal paths: the seconds until two paths first part by more than ``tol``."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.models.hsmm import initial_alpha
from teleseg.protocols.prefix import nominal_paths, shared_prefix_table
from teleseg.synthesis.reference import synthesize

from .conftest import cached_bank


def _shared_by_count(a, b, tol, dt):
    k = 0
    while k < min(len(a), len(b)) and np.linalg.norm(a[k] - b[k]) <= tol:
        k += 1
    return max(k - 1, 0) * dt


def test_nominal_paths_start_at_each_letters_first_state(small_bank):
    paths = nominal_paths(small_bank)
    assert len(paths) == len(small_bank.labels)
    for i, path in enumerate(paths):
        p = small_bank.hsmm[i]
        np.testing.assert_allclose(path[0], p.means[0, :small_bank.n_dims])
        want = synthesize(p, initial_alpha(p.initial_probs, p.duration_pmf), None,
                          p.means[0, :2], small_bank.dt, kinds=small_bank.kinds).positions
        np.testing.assert_allclose(path, want)


@pytest.mark.parametrize("tol", [0.0, 0.8, 1.5, 4.0, 1e9])
def test_the_shared_prefix_is_the_time_until_the_paths_part(small_bank, tol):
    paths = nominal_paths(small_bank)
    dt = small_bank.dt
    table = shared_prefix_table(small_bank, tol)
    L = len(paths)
    for a in range(L):
        assert table[a, a] == pytest.approx((len(paths[a]) - 1) * dt)
        for b in range(L):
            if a != b:
                assert table[a, b] == pytest.approx(_shared_by_count(paths[a], paths[b], tol, dt))
    np.testing.assert_array_equal(table, table.T)
    if tol == 1e9:  # nothing parts: as long as the shorter letter
        for a in range(L):
            for b in range(a + 1, L):
                n = min(len(paths[a]), len(paths[b]))
                assert table[a, b] == pytest.approx((n - 1) * dt)
    assert shared_prefix_table(small_bank).tolist() == shared_prefix_table(small_bank,
                                                                           1.5).tolist()


@pytest.fixture(scope="module")
def uneven_bank(letters2d):
    """Two 2Dletters letters whose nominal paths last differently long (I and W)."""
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.dataset import Dataset

    ds = Dataset("2Dletters", {L: letters2d[L].subset(slice(0, 8)) for L in "IW"})
    return cached_bank("prefix_uneven_bank",
                       lambda: train_bank(ds, TrainConfig(n_states=6, max_iter=10)))


def test_letters_of_different_lengths_share_at_most_the_shorter(uneven_bank):
    paths = nominal_paths(uneven_bank)
    dt = uneven_bank.dt
    lengths = [len(p) for p in paths]
    assert len(set(lengths)) > 1
    table = shared_prefix_table(uneven_bank, 1e9)
    assert table[0, 1] == table[1, 0] == pytest.approx((min(lengths) - 1) * dt)
    table = shared_prefix_table(uneven_bank, 1.0)
    assert table[0, 1] == pytest.approx(_shared_by_count(paths[0], paths[1], 1.0, dt))


def test_paths_exactly_tol_apart_are_still_drawn_alike(small_bank):
    # "within tol" includes tol itself: with tol the largest distance of two paths over the
    # shorter one's length, they part nowhere, and share the whole shorter letter
    paths = nominal_paths(small_bank)
    a, b = 0, 1
    n = min(len(paths[a]), len(paths[b]))
    tol = float(np.linalg.norm(paths[a][:n] - paths[b][:n], axis=-1).max())
    assert tol > 0
    table = shared_prefix_table(small_bank, tol)
    assert table[a, b] == table[b, a] == pytest.approx((n - 1) * small_bank.dt)
