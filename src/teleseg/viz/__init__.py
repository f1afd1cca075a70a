"""Figures of the model bank (matplotlib, headless); see :mod:`teleseg.viz.figures`."""

from .figures import (
    DEFAULT_LETTERS,
    check_dataset,
    plot_gmm_alphabet,
    plot_hsmm_letter,
    plot_segments,
    plot_training,
    write_figures,
)

__all__ = [
    "DEFAULT_LETTERS",
    "check_dataset",
    "plot_gmm_alphabet",
    "plot_hsmm_letter",
    "plot_segments",
    "plot_training",
    "write_figures",
]
