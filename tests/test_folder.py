"""load_folder / write_folder: users' own demonstrations as ROOT/<label>/*.csv."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleseg.data.dataset import DataError, Dataset, Demos
from teleseg.data.folder import DEFAULT_DT, load_folder, write_folder


def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def csv_text(cols, rows):
    return ",".join(cols) + "\n" + "".join(",".join(repr(float(v)) for v in r) + "\n"
                                           for r in rows)


def make_dataset(rng, labels="AB", n_demos=3, n_samples=50, dt=0.02, pen=False):
    letters = {}
    for L in labels:
        pos = rng.normal(size=(n_demos, n_samples, 2)).cumsum(axis=1)
        p = rng.random((n_demos, n_samples)) > 0.2 if pen else None
        letters[L] = Demos(L, pos, dt, tuple(f"{L}{i}" for i in range(n_demos)), p)
    return Dataset("synthetic", letters)


# ---------------------------------------------------------------- round trip


@pytest.mark.parametrize("pen", [False, True])
def test_round_trip(tmp_path, pen):
    ds = make_dataset(np.random.default_rng(0), pen=pen)
    write_folder(ds, tmp_path / "mine")
    back = load_folder(tmp_path / "mine", n_samples=50)
    assert back.name == "mine"
    assert back.labels == ["A", "B"]
    assert back.dt == pytest.approx(0.02, rel=1e-12)
    for L in ds:
        np.testing.assert_allclose(back[L].pos, ds[L].pos, rtol=0, atol=1e-9)
        assert back[L].sources == tuple(f"{L}/{i:03d}.csv" for i in range(3))
        if pen:
            np.testing.assert_array_equal(back[L].pen, ds[L].pen)
        else:
            assert back[L].pen is None
    assert load_folder(tmp_path / "mine", n_samples=50, dt=0.5).dt == 0.5


def test_write_refuses_non_empty_folder(tmp_path):
    ds = make_dataset(np.random.default_rng(1))
    write(tmp_path / "x.txt", "hello")
    with pytest.raises(DataError, match="not empty"):
        write_folder(ds, tmp_path)


def test_real_letters_round_trip(tmp_path):
    import os
    from pathlib import Path

    from teleseg.data import letters2d

    data = Path(os.environ.get("TELESEG_DATA")
                or Path(__file__).resolve().parents[1].parent / "shared" / "data" / "2Dletters")
    if not letters2d.available(data):
        pytest.skip(f"2Dletters not found at {data}")
    ds = letters2d.load_2dletters(data, letters="AZ")
    write_folder(ds, tmp_path / "letters")
    back = load_folder(tmp_path / "letters", n_samples=200)
    assert back.dt == pytest.approx(ds.dt)
    for L in "AZ":
        np.testing.assert_allclose(back[L].pos, ds[L].pos, atol=1e-9)


# ---------------------------------------------------------------- resampling


def test_resample_by_time_is_linear_interpolation(tmp_path):
    # x = 2 t, y = t^2 sampled at non-uniform times; resampled on a uniform time grid.
    t = np.array([0.0, 0.1, 0.15, 0.4, 0.7, 1.0])
    write(tmp_path / "d" / "L" / "a.csv", csv_text("txy", np.c_[t, 2 * t, t ** 2]))
    ds = load_folder(tmp_path / "d", n_samples=11)
    grid = np.linspace(0, 1, 11)
    pos = ds["L"].pos[0]
    np.testing.assert_allclose(pos[:, 0], 2 * grid, atol=1e-12)  # linear: exact
    np.testing.assert_allclose(pos[:, 1], np.interp(grid, t, t ** 2), atol=1e-12)
    assert ds.dt == pytest.approx(0.1)


def test_dt_is_mean_over_files_with_time(tmp_path):
    write(tmp_path / "A" / "1.csv", csv_text("txy", [[0, 0, 0], [1, 1, 0], [2, 2, 0]]))
    write(tmp_path / "B" / "1.csv", csv_text("txy", [[5, 0, 0], [9, 1, 1]]))
    ds = load_folder(tmp_path, n_samples=5)
    assert ds.dt == pytest.approx(((2 / 4) + (4 / 4)) / 2)


def test_dt_default_when_some_file_lacks_time(tmp_path):
    write(tmp_path / "A" / "1.csv", csv_text("txy", [[0, 0, 0], [1, 1, 0]]))
    write(tmp_path / "A" / "2.csv", csv_text("xy", [[0, 0], [1, 1]]))
    assert load_folder(tmp_path, n_samples=5).dt == DEFAULT_DT == 0.01


def test_resample_by_arc_length_uniform_spacing_on_a_line(tmp_path):
    # A straight line sampled very non-uniformly, with repeated points.
    s = np.array([0.0, 0.01, 0.01, 0.02, 0.5, 0.5, 0.51, 3.0, 10.0, 10.0])
    d = np.array([0.6, 0.8])
    write(tmp_path / "A" / "line.csv", csv_text("xy", s[:, None] * d + [1.0, -2.0]))
    pos = load_folder(tmp_path, n_samples=21)["A"].pos[0]
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.5, atol=1e-12)
    np.testing.assert_allclose(pos[0], [1.0, -2.0])
    np.testing.assert_allclose(pos[-1], 10 * d + [1.0, -2.0])


def test_resample_by_arc_length_on_a_circle(tmp_path):
    # Densely but unevenly sampled circle: resampled points are evenly spaced in angle.
    u = np.linspace(0, 1, 4001) ** 2 * 2 * np.pi
    write(tmp_path / "O" / "c.csv", csv_text("xy", np.c_[3 * np.cos(u), 3 * np.sin(u)]))
    pos = load_folder(tmp_path, n_samples=13)["O"].pos[0]
    ang = np.unwrap(np.arctan2(pos[:, 1], pos[:, 0]))
    np.testing.assert_allclose(np.diff(ang), 2 * np.pi / 12, atol=1e-4)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0, 10), min_size=2, max_size=30), st.integers(2, 40))
def test_arc_length_property_monotone_line(tmp_path_factory, xs, n):
    """Any sampling of a segment (with repeats, back-free) resamples to uniform steps."""
    xs = np.sort(np.asarray(xs))
    if xs[-1] - xs[0] < 1e-6:
        return
    root = tmp_path_factory.mktemp("prop")
    write(root / "A" / "a.csv", csv_text("xy", np.c_[xs, 0 * xs]))
    pos = load_folder(root, n_samples=n)["A"].pos[0]
    np.testing.assert_allclose(np.diff(pos[:, 0]), (xs[-1] - xs[0]) / (n - 1), atol=1e-9)
    np.testing.assert_allclose(pos[:, 1], 0)


# ---------------------------------------------------------------- pen


def test_pen_by_time_takes_previous_sample(tmp_path):
    rows = [[0.0, 0, 0, 1], [1.0, 1, 0, 1], [2.0, 2, 0, 0], [3.0, 3, 0, 1], [4.0, 4, 0, 1]]
    write(tmp_path / "A" / "a.csv", csv_text(["t", "x", "y", "pen"], rows))
    write(tmp_path / "A" / "b.csv", csv_text("txy", [[0, 0, 0], [4, 4, 0]]))
    write(tmp_path / "B" / "b.csv", csv_text("txy", [[0, 0, 0], [4, 4, 0]]))
    ds = load_folder(tmp_path, n_samples=9)  # grid 0, .5, 1, ..., 4
    np.testing.assert_array_equal(ds["A"].pen[0], [1, 1, 1, 1, 0, 0, 1, 1, 1])
    assert ds["A"].pen.dtype == bool
    assert ds["A"].pen[1].all()  # file without pen: pen down throughout
    assert ds["B"].pen is None


def test_pen_by_arc_length_two_strokes(tmp_path):
    # Stroke 1 from (0,0) to (2,0); pen-up move to (2,2); stroke 2 from (2,2) to (4,2).
    rows = [[0, 0, 1], [2, 0, 1], [2, 0, 0], [2, 2, 0], [2, 2, 1], [4, 2, 1]]
    write(tmp_path / "A" / "a.csv", "x, Y ,Pen\n" + "\n".join(",".join(map(str, r))
                                                             for r in rows) + "\n")
    d = load_folder(tmp_path, n_samples=7)["A"]  # path length 6, steps of 1
    np.testing.assert_allclose(d.pos[0], [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [3, 2],
                                          [4, 2]], atol=1e-12)
    np.testing.assert_array_equal(d.pen[0], [1, 1, 0, 0, 1, 1, 1])


def test_ignores_unknown_columns_comments_blank_lines_and_other_files(tmp_path):
    write(tmp_path / "A" / "a.csv", "# recorded by me\nid,x,y,pressure\n\n1,0,0,0.3\n2,1,1,0.2\n")
    write(tmp_path / "A" / "notes.txt", "not data")
    write(tmp_path / "A" / "sub" / "deep.csv", "garbage")
    write(tmp_path / ".hidden" / "x.csv", "garbage")
    write(tmp_path / "README.md", "about my data")
    ds = load_folder(tmp_path, n_samples=3)
    assert ds.labels == ["A"] and ds["A"].n_demos == 1
    np.testing.assert_allclose(ds["A"].pos[0], [[0, 0], [0.5, 0.5], [1, 1]])


def test_files_sorted_by_name(tmp_path):
    for name, x in [("b.csv", 2.0), ("a.csv", 1.0), ("c.CSV", 3.0)]:
        write(tmp_path / "A" / name, csv_text("xy", [[x, 0], [x, 1]]))
    d = load_folder(tmp_path, n_samples=2)["A"]
    assert d.sources == ("A/a.csv", "A/b.csv", "A/c.CSV")
    np.testing.assert_allclose(d.pos[:, 0, 0], [1, 2, 3])


# ---------------------------------------------------------------- bad input

GOOD = "x,y\n0,0\n1,1\n"

BAD_FILES = {
    "empty.csv": ("", "empty file"),
    "blank.csv": ("\n\n  \n", "empty file"),
    "header_only.csv": ("x,y\n", "no data lines"),
    "one_row.csv": ("x,y\n1,2\n", "only 1 sample"),
    "no_y.csv": ("x,z\n1,2\n3,4\n", "missing column(s) y"),
    "no_xy.csv": ("a,b\n1,2\n3,4\n", "missing column(s) x, y"),
    "dup.csv": ("x,y,x\n1,2,3\n3,4,5\n", "'x' appears 2 times"),
    "text.csv": ("x,y\n0,0\n1,abc\n", "line 3: column 'y': 'abc' is not a number"),
    "empty_cell.csv": ("x,y\n0,0\n,1\n", "line 3: column 'x'"),
    "nan.csv": ("x,y\n0,0\nnan,1\n", "line 3: column 'x': value 'nan' is not finite"),
    "inf.csv": ("x,y\n0,inf\n1,1\n", "line 2: column 'y': value 'inf' is not finite"),
    "short_row.csv": ("x,y\n0,0\n1\n", "line 3: 1 fields, header has 2"),
    "t_equal.csv": ("t,x,y\n0,0,0\n1,1,1\n1,2,2\n", "line 4: column 't' is not strictly"),
    "t_back.csv": ("t,x,y\n0,0,0\n-1,1,1\n", "not strictly increasing"),
    "pen.csv": ("x,y,pen\n0,0,1\n1,1,2\n", "line 3: column 'pen' must be 0 (up) or 1"),
    "pen_half.csv": ("x,y,pen\n0,0,0.5\n1,1,1\n", "column 'pen'"),
    "still.csv": ("x,y\n1,1\n1,1\n1,1\n", "zero length"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_file_names_the_file(tmp_path, name):
    text, problem = BAD_FILES[name]
    write(tmp_path / "A" / "ok.csv", GOOD)
    write(tmp_path / "B" / name, text)
    with pytest.raises(DataError) as ei:
        load_folder(tmp_path)
    msg = str(ei.value)
    assert str(tmp_path / "B" / name) in msg
    assert problem in msg


def test_zero_length_with_time_is_fine(tmp_path):
    write(tmp_path / "A" / "still.csv", "t,x,y\n0,1,1\n1,1,1\n")
    np.testing.assert_allclose(load_folder(tmp_path, n_samples=4)["A"].pos[0], 1)


def test_bad_bytes_names_the_file(tmp_path):
    (tmp_path / "A").mkdir()
    (tmp_path / "A" / "bin.csv").write_bytes(b"x,y\n\xff\xfe\x00\n")
    with pytest.raises(DataError, match="bin.csv"):
        load_folder(tmp_path)


def test_root_missing(tmp_path):
    with pytest.raises(DataError, match="does not exist") as ei:
        load_folder(tmp_path / "nope")
    assert "nope" in str(ei.value)


def test_root_is_a_file(tmp_path):
    f = write(tmp_path / "f.csv", GOOD)
    with pytest.raises(DataError, match="not a folder") as ei:
        load_folder(f)
    assert "f.csv" in str(ei.value)


def test_no_label_folders(tmp_path):
    write(tmp_path / "README.md", "hi")
    with pytest.raises(DataError, match="no label folders") as ei:
        load_folder(tmp_path)
    assert str(tmp_path) in str(ei.value)


def test_csv_directly_in_root(tmp_path):
    write(tmp_path / "A" / "ok.csv", GOOD)
    write(tmp_path / "stray.csv", GOOD)
    with pytest.raises(DataError, match="stray.csv"):
        load_folder(tmp_path)


def test_label_folder_without_csv(tmp_path):
    write(tmp_path / "A" / "ok.csv", GOOD)
    write(tmp_path / "B" / "notes.txt", "x")
    with pytest.raises(DataError, match="has no .csv files") as ei:
        load_folder(tmp_path)
    assert str(tmp_path / "B") in str(ei.value)


def test_min_demos(tmp_path):
    for i in range(3):
        write(tmp_path / "A" / f"{i}.csv", GOOD)
    write(tmp_path / "B" / "0.csv", GOOD)
    assert load_folder(tmp_path, min_demos=1)["A"].n_demos == 3
    with pytest.raises(DataError) as ei:
        load_folder(tmp_path, min_demos=2)
    msg = str(ei.value)
    assert str(tmp_path / "B") in msg and "has 1 demonstration" in msg and "at least 2" in msg


def test_bad_arguments(tmp_path):
    write(tmp_path / "A" / "ok.csv", GOOD)
    with pytest.raises(ValueError):
        load_folder(tmp_path, n_samples=1)
    with pytest.raises(ValueError):
        load_folder(tmp_path, dt=0.0)
