"""Tests of the simulated writers (teleseg.data.writers)."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.data.dataset import DataError
from teleseg.data.folder import load_folder
from teleseg.data.writers import (
    SIZE_RANGE,
    generate_writers,
    write_writers_folder,
    writer_letter,
    writer_of,
    writer_style,
    writers_of,
)


def test_seeded_and_independent_of_what_else_is_generated():
    a = writer_letter("B", 3, n_reps=3, seed=1)
    b = writer_letter("B", 3, n_reps=3, seed=1)
    np.testing.assert_array_equal(a.pos, b.pos)
    c = writer_letter("B", 3, n_reps=1, seed=1, first_rep=2)
    np.testing.assert_array_equal(c.pos[0], a.pos[2])
    ds = generate_writers([5, 3], n_reps=3, letters="AB", seed=1)
    np.testing.assert_array_equal(ds["B"].pos[3:], a.pos)
    assert not np.allclose(writer_letter("B", 3, n_reps=1, seed=2).pos, a.pos[:1])
    assert a.sources[1] == "writer:B:seed1:w03#r01"


def test_shapes_units_and_rest_at_the_ends():
    d = writer_letter("W", 0, n_reps=4, n_samples=150, dt=0.02)
    assert d.pos.shape == (4, 150, 2) and d.dt == 0.02
    assert np.all(np.isfinite(d.pos)) and np.abs(d.pos).max() < 20
    v = np.linalg.norm(np.gradient(d.pos, d.dt, axis=1), axis=-1)
    assert np.all(v[:, 0] < 0.2 * v.max(1)) and np.all(v[:, -1] < 0.2 * v.max(1))


def test_styles_differ_and_stay_in_their_ranges():
    styles = [writer_style(w) for w in range(40)]
    sizes = np.array([s.size for s in styles])
    assert np.all((sizes >= SIZE_RANGE[0]) & (sizes <= SIZE_RANGE[1])) and sizes.std() > 0.05
    assert np.std([s.slant for s in styles]) > 0.1
    assert np.std([s.shift[0] for s in styles]) > 1.0


def test_a_writer_is_more_alike_to_themself_than_to_others():
    ds = generate_writers(range(6), n_reps=3, letters="R")
    pos = ds["R"].pos
    w = writers_of(ds["R"])
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1).mean(-1)  # (n, n) mean distance
    same = w[:, None] == w[None]
    off = ~np.eye(len(w), dtype=bool)
    assert d[same & off].mean() < 0.5 * d[~same].mean()


def test_consistency_scales_the_spread_of_repetitions():
    styles = {w: writer_style(w).consistency for w in range(30)}
    steady = min(styles, key=styles.get)
    shaky = max(styles, key=styles.get)

    def spread(w):
        p = writer_letter("S", w, n_reps=8).pos
        return np.linalg.norm(p - p.mean(0), axis=-1).mean()

    assert spread(steady) < spread(shaky)


def test_folder_round_trip_and_writer_names(tmp_path):
    ds = generate_writers([2, 11], n_reps=2, letters="AC")
    root = write_writers_folder(ds, tmp_path / "w")
    assert (root / "A" / "w11_r01.csv").is_file()
    back = load_folder(root)
    np.testing.assert_allclose(back["C"].pos, ds["C"].pos, atol=1e-9)
    assert abs(back.dt - ds.dt) < 1e-12
    assert list(writers_of(back["A"])) == ["w02", "w02", "w11", "w11"]
    assert list(writers_of(ds["A"])) == ["w02", "w02", "w11", "w11"]
    assert writer_of("A/anna_3.csv") == "anna" and writer_of("A/007.csv") == "007"
    with pytest.raises(DataError, match="not an empty folder"):
        write_writers_folder(ds, root)


def test_bad_arguments():
    with pytest.raises(DataError, match="unknown letter"):
        writer_letter("a", 0)
    with pytest.raises(DataError, match="n_reps"):
        writer_letter("A", 0, n_reps=0)
    with pytest.raises(DataError, match="writers is empty"):
        generate_writers([])


def test_another_hand_for_the_same_writer():
    """style= changes only the hand: the writer's own style gives the same letters, a
    slanted one other letters."""
    import dataclasses

    st = writer_style(4, seed=3)
    same = writer_letter("H", 4, 2, seed=3, style=st).pos
    np.testing.assert_array_equal(same, writer_letter("H", 4, 2, seed=3).pos)
    other = writer_letter("H", 4, 2, seed=3, style=dataclasses.replace(st, slant=st.slant + 0.3))
    assert np.abs(other.pos - same).max() > 0.5  # leans
    with pytest.raises(DataError, match="WriterStyle"):
        writer_letter("H", 4, style={"slant": 0.3})
