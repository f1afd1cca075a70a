"""Figures: every file is written, is a real PNG, and mismatched data are refused."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.cloud.train import TrainConfig, train_bank
from teleseg.data.dataset import Dataset
from teleseg.data.generator import generate_dataset
from teleseg.viz import (
    check_dataset,
    plot_gmm_alphabet,
    plot_hsmm_letter,
    plot_segments,
    plot_training,
    write_figures,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def small():
    ds = generate_dataset(letters="ABCG", n_demos=4, seed=0)
    return train_bank(ds, TrainConfig(n_states=5, max_iter=5)), ds


def assert_png(path, min_pixels: int = 300):
    from matplotlib.image import imread

    blob = path.read_bytes()
    assert blob[:8] == PNG_MAGIC, path
    assert len(blob) > 10_000, f"{path}: only {len(blob)} bytes"
    img = imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    assert min(img.shape[:2]) >= min_pixels
    assert float(np.std(img[..., :3])) > 0.01, f"{path}: blank image"


def test_write_figures(small, tmp_path):
    bank, ds = small
    paths = write_figures(bank, ds, tmp_path / "figs")
    names = sorted(p.name for p in paths)
    # default letters A G H B P K, filtered to the bank's labels in that order
    assert names == sorted(["fig4_gmm_alphabet.png", "training.png", "motion_tree.png",
                            *(f"fig5_hsmm_{L}.png" for L in "AGB"),
                            *(f"segments_{L}.png" for L in "AGB")])
    for p in paths:
        assert p.parent == tmp_path / "figs"
        assert p.is_file()
        assert_png(p)


def test_explicit_letters(small, tmp_path):
    bank, ds = small
    paths = write_figures(bank, ds, tmp_path, letters=["C"])
    assert {p.name for p in paths} == {"fig4_gmm_alphabet.png", "fig5_hsmm_C.png",
                                       "segments_C.png", "training.png", "motion_tree.png"}
    with pytest.raises(ValueError, match="not in the bank"):
        write_figures(bank, ds, tmp_path, letters=["A", "Z"])


def test_single_plots_return_their_path(small, tmp_path):
    bank, ds = small
    for p in (plot_gmm_alphabet(bank, ds, tmp_path / "a" / "g.png", n_cols=2),
              plot_hsmm_letter(bank, ds, "G", tmp_path / "h.png", demo=3),
              plot_segments(bank, ds, "B", tmp_path / "s.png"),
              plot_training(bank, tmp_path / "t.png")):
        assert_png(p)
    with pytest.raises(ValueError, match="demo"):
        plot_hsmm_letter(bank, ds, "G", tmp_path / "x.png", demo=4)
    with pytest.raises(ValueError, match="not in the bank"):
        plot_segments(bank, ds, "Z", tmp_path / "x.png")


def test_mismatched_labels_raise(small, tmp_path):
    bank, ds = small
    fewer = Dataset("fewer", {L: ds[L] for L in "ABC"})
    with pytest.raises(ValueError, match="does not match the bank"):
        write_figures(bank, fewer, tmp_path)
    other = generate_dataset(letters="ABCH", n_demos=4, seed=0)
    with pytest.raises(ValueError, match="labels"):
        write_figures(bank, other, tmp_path)
    with pytest.raises(ValueError, match="dt"):
        check_dataset(bank, ds.with_dt(1 / 60))
    assert not list(tmp_path.iterdir()), "nothing is written for a mismatched dataset"


def test_segments_need_the_training_demos(small, tmp_path):
    bank, ds = small
    more = generate_dataset(letters="ABCG", n_demos=5, seed=1)
    with pytest.raises(ValueError, match="demonstrations"):
        plot_segments(bank, more, "A", tmp_path / "s.png")
