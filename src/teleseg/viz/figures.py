"""Figures of the model bank, after the reference paper.

============================  ===========================================================
:func:`plot_gmm_alphabet`     Fig. 4: every letter's GMM over its demonstrations
:func:`plot_hsmm_letter`      Fig. 5 I-II (+ durations): one letter's HSMM states, state
                              probabilities over time (smoothed and filtered), duration pmfs
:func:`plot_segments`         Fig. 2 row III: stationary-point segmentation of one letter
:func:`plot_training`         EM objective per letter and iteration
:func:`write_figures`         all of the above as PNG files
============================  ===========================================================

The figures are drawn on :class:`matplotlib.figure.Figure` objects rendered by the Agg canvas,
never through :mod:`matplotlib.pyplot`: no global state, no display needed, safe to call from a
server or a test. The math (likelihoods, filtering, smoothing, stationarity) comes from
:mod:`teleseg.models`; this module only draws.

Positions are the ``"pos"`` block of the features (``x, y`` in cm); ellipses are the 2-sigma
contours of the position block of each Gaussian (mean and covariance marginalised onto x, y).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from ..cloud.bank import Bank
from ..data.dataset import Dataset
from ..data.features import features
from ..models import hsmm as hsmm_mod
from ..models import segments as seg_mod

DEFAULT_LETTERS = ("A", "G", "H", "B", "P", "K")
"""Letters :func:`write_figures` draws Fig. 5 and the segmentation for, by default."""

DPI = 150
DEMO_COLOR = "0.72"
N_SIGMA = 2.0

__all__ = [
    "DEFAULT_LETTERS",
    "check_dataset",
    "plot_gmm_alphabet",
    "plot_hsmm_letter",
    "plot_segments",
    "plot_training",
    "write_figures",
]


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------
def check_dataset(bank: Bank, dataset: Dataset) -> None:
    """Check that ``dataset`` is (compatible with) the data ``bank`` was trained on.

    Parameters
    ----------
    bank : Bank
    dataset : Dataset
        The training data of ``bank``: same labels, time step and number of dimensions.

    Raises
    ------
    ValueError
        The labels, the time step or the number of dimensions differ.
    """
    bank_labels, data_labels = sorted(bank.labels), sorted(dataset.labels)
    if bank_labels != data_labels:
        missing = sorted(set(bank_labels) - set(data_labels))
        extra = sorted(set(data_labels) - set(bank_labels))
        raise ValueError(
            f"dataset {dataset.name!r} does not match the bank: the bank has labels "
            f"{''.join(bank_labels)}, the dataset {''.join(data_labels)} (missing from the "
            f"dataset: {''.join(missing) or '-'}; not in the bank: {''.join(extra) or '-'}); "
            "pass the data the bank was trained on")
    if not math.isclose(dataset.dt, bank.dt, rel_tol=1e-9):
        raise ValueError(f"dataset {dataset.name!r} has dt = {dataset.dt} s, the bank was "
                         f"trained at dt = {bank.dt} s")
    n_dims = dataset[dataset.labels[0]].n_dims
    if n_dims != bank.n_dims:
        raise ValueError(f"dataset {dataset.name!r} has {n_dims}-D positions, the bank "
                         f"{bank.n_dims}-D")


def _pos_block(bank: Bank) -> slice:
    """Columns of the feature vector holding the position (first two are x, y)."""
    if "pos" not in bank.kinds:
        raise ValueError(f"the bank's features {bank.kinds} contain no position block to draw")
    i = bank.kinds.index("pos") * bank.n_dims
    return slice(i, i + min(bank.n_dims, 2))


def _colors(n: int) -> np.ndarray:
    """``n`` distinct RGBA colours in a fixed order (state / component / segment index)."""
    from matplotlib import colormaps

    if n <= 10:
        return colormaps["tab10"](np.arange(n))
    c = colormaps["turbo"](np.linspace(0.05, 0.95, n))
    c[:, :3] *= 0.85  # darker: the yellows stay legible as text on white
    return c


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _add_ellipse(ax, mean: np.ndarray, cov: np.ndarray, color, n_sigma: float = N_SIGMA,
                 alpha: float = 0.35) -> None:
    """``n_sigma`` contour of the 2-D Gaussian ``N(mean, cov)``, filled, with an outline."""
    vals, vecs = np.linalg.eigh(cov)
    vals = np.clip(vals, 0.0, None)
    angle = math.degrees(math.atan2(vecs[1, -1], vecs[0, -1]))
    w, h = 2.0 * n_sigma * np.sqrt(vals[::-1])
    ax.add_patch(Ellipse(mean, w, h, angle=angle, facecolor=(*color[:3], alpha),
                         edgecolor=color, linewidth=1.0, zorder=3))


def _draw_gaussians(ax, means: np.ndarray, covs: np.ndarray, block: slice, colors,
                    numbers: bool = False, fontsize: float = 8) -> None:
    for k in range(means.shape[0]):
        m = means[k, block]
        c = covs[k, block, block]
        _add_ellipse(ax, m, c, colors[k])
        if numbers:
            ax.text(m[0], m[1], str(k + 1), ha="center", va="center", fontsize=fontsize,
                    fontweight="bold", color="black", zorder=5,
                    bbox=dict(boxstyle="circle,pad=0.15", facecolor="white",
                              edgecolor=colors[k], linewidth=1.0, alpha=0.9))
        else:
            ax.plot(*m, "o", color=colors[k], markersize=2.5, zorder=4)


def _draw_demos(ax, pos: np.ndarray, color=DEMO_COLOR, linewidth: float = 0.8) -> None:
    for p in pos:
        ax.plot(p[:, 0], p[:, 1], color=color, linewidth=linewidth, zorder=1)


def _xy_axes(ax, xlabel: bool = True, ylabel: bool = True, adjustable: str = "datalim") -> None:
    ax.set_aspect("equal", adjustable=adjustable)
    if xlabel:
        ax.set_xlabel("x [cm]")
    if ylabel:
        ax.set_ylabel("y [cm]")


def _letter(bank: Bank, dataset: Dataset, label: str):
    """The demonstrations of ``label``, after checking the label exists in both."""
    if label not in bank.labels:
        raise ValueError(f"label {label!r} is not in the bank (it has {''.join(bank.labels)})")
    if label not in dataset.labels:
        raise ValueError(f"label {label!r} is not in dataset {dataset.name!r}")
    return dataset[label]


# --------------------------------------------------------------------------------------------
# Fig. 4: the GMM alphabet
# --------------------------------------------------------------------------------------------
def plot_gmm_alphabet(bank: Bank, dataset: Dataset, path: str | os.PathLike,
                      n_cols: int = 7) -> Path:
    """Fig. 4: every letter's GMM (2-sigma position ellipses) over its demonstrations.

    Parameters
    ----------
    bank : Bank
    dataset : Dataset
        The data ``bank`` was trained on (see :func:`check_dataset`); its demonstrations are
        drawn in light grey.
    path : path-like
        Where to write the PNG.
    n_cols : int
        Letters per row of the grid (4 x 7 for the full alphabet).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    check_dataset(bank, dataset)
    block = _pos_block(bank)
    labels = bank.labels
    n_cols = max(1, min(int(n_cols), len(labels)))
    n_rows = math.ceil(len(labels) / n_cols)
    fig = _new_figure(1.9 * n_cols + 0.4, 2.0 * n_rows + 0.6)
    axes = np.atleast_2d(fig.subplots(n_rows, n_cols, sharex=True, sharey=True,
                                      squeeze=False))
    colors = _colors(bank.gmm.means.shape[1])
    for i, ax in enumerate(axes.flat):
        if i >= len(labels):
            ax.set_axis_off()
            continue
        L = labels[i]
        g = bank.letter_gmm(L)
        _draw_demos(ax, dataset[L].pos, linewidth=0.6)
        _draw_gaussians(ax, g.means, g.covs, block, colors)
        ax.set_title(L, fontsize=11, fontweight="bold", pad=2)
        r, c = divmod(i, n_cols)
        last_in_col = i + n_cols >= len(labels)
        _xy_axes(ax, xlabel=last_in_col, ylabel=c == 0, adjustable="box")
        ax.tick_params(labelsize=7, labelbottom=last_in_col)
    K = bank.gmm.means.shape[1]
    fig.suptitle(f"GMM spatial encoding, K = {K} components per letter: {N_SIGMA:g}-sigma "
                 f"position ellipses over the training demonstrations (grey)", fontsize=11)
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# Fig. 5: one letter's HSMM
# --------------------------------------------------------------------------------------------
def _state_probs_panel(ax, t: np.ndarray, probs: np.ndarray, colors, title: str) -> None:
    for k in range(probs.shape[1]):
        ax.plot(t, probs[:, k], color=colors[k], linewidth=1.4, label=str(k + 1))
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlim(t[0], t[-1])
    ax.set_ylabel("probability")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)


def plot_hsmm_letter(bank: Bank, dataset: Dataset, label: str, path: str | os.PathLike,
                     demo: int = 0) -> Path:
    """Fig. 5 I-II for one letter, plus the state duration distributions.

    Panels: (I) the HSMM states' 2-sigma position ellipses, numbered in state order, over the
    training demonstrations (the one analysed in II in black, its start marked by a circle);
    (II) the state probabilities of that demonstration over time, smoothed
    ``p(z_t | x_1..T)`` (:func:`teleseg.models.hsmm.forward_backward`) and filtered
    ``p(z_t | x_1..t)`` (:func:`teleseg.models.hsmm.forward_filter`, eq. 10, what the Remote
    sees online); (III) the duration pmf of every state, in seconds.

    Parameters
    ----------
    bank : Bank
    dataset : Dataset
        The data ``bank`` was trained on (see :func:`check_dataset`).
    label : str
        The letter to draw.
    path : path-like
        Where to write the PNG.
    demo : int
        Which demonstration of ``label`` to analyse in (II).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    check_dataset(bank, dataset)
    d = _letter(bank, dataset, label)
    if not 0 <= demo < d.n_demos:
        raise ValueError(f"demo must be in 0..{d.n_demos - 1} for label {label!r}, got {demo}")
    block = _pos_block(bank)
    params = bank.letter_hsmm(label)
    K = params.n_states
    colors = _colors(K)
    dt = bank.dt

    x = features(d.pos[demo], dt, bank.kinds)
    ll = params.log_likelihoods(x)
    smoothed = hsmm_mod.forward_backward(params, ll).smoothed_probs
    filtered = hsmm_mod.forward_filter(params, ll).filtered_probs
    t = np.arange(x.shape[0]) * dt

    fig = _new_figure(13.0, 6.8)
    gs = fig.add_gridspec(3, 2, width_ratios=[1.0, 1.45])
    ax0 = fig.add_subplot(gs[:, 0])
    ax_s = fig.add_subplot(gs[0, 1])
    ax_f = fig.add_subplot(gs[1, 1], sharex=ax_s)
    ax_d = fig.add_subplot(gs[2, 1])

    _draw_demos(ax0, d.pos)
    p = d.pos[demo]
    ax0.plot(p[:, 0], p[:, 1], color="black", linewidth=1.1, zorder=2,
             label=f"demonstration {demo + 1} (analysed in II)")
    ax0.plot(*p[0, :2], "o", markersize=8, markerfacecolor="none", markeredgecolor="black",
             markeredgewidth=1.5, zorder=6, label="start")
    _draw_gaussians(ax0, params.means, params.covs, block, colors, numbers=True, fontsize=9)
    _xy_axes(ax0)
    ax0.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=8, frameon=False,
               ncol=2)
    ax0.set_title(f"(I) HSMM states over {d.n_demos} demonstrations", fontsize=10, pad=22)

    _state_probs_panel(ax_s, t, smoothed, colors,
                       "(II a) smoothed state probabilities  p(z_t | x_1..T)  (forward-backward)")
    _state_probs_panel(ax_f, t, filtered, colors,
                       "(II b) filtered state probabilities  p(z_t | x_1..t)  (forward, eq. 10)")
    ax_f.set_xlabel("time [s]")
    ax_s.tick_params(labelbottom=False)
    ax_s.legend(title="state", fontsize=7, title_fontsize=7, ncol=K, loc="upper center",
                bbox_to_anchor=(0.5, -0.02), frameon=False, handlelength=1.2,
                columnspacing=0.8)

    pmf = params.duration_pmf
    dur = np.arange(1, pmf.shape[1] + 1) * dt
    for k in range(K):
        ax_d.plot(dur, pmf[k], color=colors[k], linewidth=1.4)
        mean = float(pmf[k] @ dur)
        ax_d.axvline(mean, color=colors[k], linewidth=0.8, linestyle=":")
    # the pmfs are defined up to Dmax (a safety margin); show where their mass is
    cdf = np.cumsum(pmf, axis=1)
    upper = dur[min(pmf.shape[1] - 1, int(np.max(np.argmax(cdf >= 0.9995, axis=1))))]
    ax_d.set_xlim(0, min(dur[-1], 1.15 * upper))
    ax_d.set_ylim(bottom=0)
    ax_d.set_xlabel("state duration [s]")
    ax_d.set_ylabel("probability")
    ax_d.set_title(f"(III) state duration pmfs ({bank.durations.kind}; dotted: means)",
                   fontsize=10)
    ax_d.grid(alpha=0.3)

    fig.suptitle(f"HSMM of letter {label!r}: K = {K} states, dt = {dt:g} s", fontsize=12)
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# Stationary-point segmentation (Fig. 2, row III)
# --------------------------------------------------------------------------------------------
def plot_segments(bank: Bank, dataset: Dataset, label: str, path: str | os.PathLike) -> Path:
    """Stationary-point segmentation of one letter (section 5.1, Fig. 2 row III).

    Panels: (left) the training demonstrations coloured by segment (each demo cut at its own
    boundaries), their stationary points (eq. 5, small black dots) and the waypoints (cluster
    centroids of eq. 6, numbered in drawing order); (right, top) the speed of every
    demonstration over time, coloured by segment, with the nominal (median) boundaries as
    dashed lines; (right, bottom) the normalised stationarity score ``H`` (log scale) with the
    threshold below which a sample is stationary.

    Parameters
    ----------
    bank : Bank
    dataset : Dataset
        The data ``bank`` was trained on (see :func:`check_dataset`); the per-demonstration
        boundaries stored in the bank refer to its demonstrations.
    label : str
    path : path-like
        Where to write the PNG.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    check_dataset(bank, dataset)
    d = _letter(bank, dataset, label)
    model = bank.segments[label]
    if model.boundaries.shape[0] != d.n_demos or model.n_samples != d.n_samples:
        raise ValueError(f"label {label!r}: the bank's segmentation was learnt from "
                         f"{model.boundaries.shape[0]} demonstrations of {model.n_samples} "
                         f"samples, the dataset has {d.n_demos} of {d.n_samples}")
    pos, dt = d.pos, bank.dt
    H = seg_mod.stationarity(pos, dt, model.scale)
    events = seg_mod.stationary_events(H, model.threshold)
    speed = np.linalg.norm(np.gradient(pos, dt, axis=1), axis=-1)
    t = np.arange(d.n_samples) * dt
    S = model.n_segments
    colors = _colors(S)

    fig = _new_figure(13.0, 6.2)
    gs = fig.add_gridspec(2, 2, width_ratios=[1.0, 1.45])
    ax0 = fig.add_subplot(gs[:, 0])
    ax_v = fig.add_subplot(gs[0, 1])
    ax_h = fig.add_subplot(gs[1, 1], sharex=ax_v)

    for i in range(d.n_demos):
        b = model.boundaries[i]
        for s in range(S):
            sl = slice(int(b[s]), int(b[s + 1]) + 1)
            lab = f"segment {s + 1}" if i == 0 else None
            ax0.plot(pos[i, sl, 0], pos[i, sl, 1], color=colors[s], linewidth=0.9, alpha=0.8,
                     zorder=1, label=lab)
            ax_v.plot(t[sl], speed[i, sl], color=colors[s], linewidth=0.8, alpha=0.7)
            ax_h.plot(t[sl], H[i, sl], color=colors[s], linewidth=0.7, alpha=0.6)
        ev = events[i]
        ax0.plot(pos[i, ev, 0], pos[i, ev, 1], "o", color="black", markersize=2.5, zorder=3,
                 label="stationary points" if i == 0 else None)
        ax_v.plot(t[ev], speed[i, ev], "o", color="black", markersize=2.0, zorder=3)
    for k, w in enumerate(model.waypoints):
        ax0.text(w[0], w[1], str(k), ha="center", va="center", fontsize=9, fontweight="bold",
                 zorder=5, bbox=dict(boxstyle="circle,pad=0.2", facecolor="white",
                                     edgecolor="black", linewidth=1.2))
    ax0.plot([], [], "o", markerfacecolor="white", markeredgecolor="black", markersize=8,
             label="waypoints (centroids)")
    _xy_axes(ax0)
    ax0.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3,
               frameon=False)
    ax0.set_title(f"demonstrations, stationary points and {model.n_clusters} waypoints",
                  fontsize=10, pad=34)

    for ax in (ax_v, ax_h):
        for k, tb in enumerate(model.nominal_boundaries):
            ax.axvline(tb * dt, color="black", linestyle="--", linewidth=0.8, alpha=0.7)
            if ax is ax_v:
                ax.text(tb * dt, 1.01, str(k), transform=ax.get_xaxis_transform(),
                        ha="center", va="bottom", fontsize=8, fontweight="bold")
        ax.grid(alpha=0.3)
    ax_v.set_xlim(t[0], t[-1])
    ax_v.set_ylim(bottom=0)
    ax_v.set_ylabel("speed [cm/s]")
    ax_v.set_title("speed, nominal boundaries (dashed, numbered by waypoint)", fontsize=10,
                   pad=14)
    ax_v.tick_params(labelbottom=False)
    ax_h.set_yscale("log")
    # the pen rests at the ends, where H falls by orders of magnitude: keep the threshold region
    ax_h.set_ylim(model.threshold / 300.0, 3.0 * float(np.max(H)))
    ax_h.axhline(model.threshold, color="red", linewidth=1.0,
                 label=f"threshold {model.threshold:g}")
    ax_h.set_ylabel("H (normalised)")
    ax_h.set_xlabel("time [s]")
    ax_h.set_title("stationarity  H = |v|^2 / med|v|^2 + |a|^2 / med|a|^2  (eq. 5)",
                   fontsize=10)
    ax_h.legend(fontsize=8, loc="lower right")

    durs = ", ".join(f"{x * dt:.2f}" for x in model.durations)
    fig.suptitle(f"Stationary-point segmentation of letter {label!r}: {S} segments, "
                 f"durations {durs} s", fontsize=12)
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# Training history
# --------------------------------------------------------------------------------------------
def plot_training(bank: Bank, path: str | os.PathLike) -> Path:
    """EM objective of every letter's HSMM training, one line per letter.

    The objective (log-likelihood of the training demonstrations plus the covariance prior,
    stored per iteration in ``bank.training["history"]``) is divided by the number of training
    samples of the letter, so letters with different numbers of demonstrations compare. Left:
    the objective per sample; right: its increase per iteration (log scale) with the stopping
    tolerance ``tol`` of the training configuration.

    Parameters
    ----------
    bank : Bank
    path : path-like
        Where to write the PNG.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    history = bank.training.get("history", {})
    n_demos = bank.data.get("n_demos", {})
    n_samples = bank.data.get("n_samples", 1)
    tol = bank.training.get("config", {}).get("tol")
    colors = _colors(len(bank.labels))

    fig = _new_figure(12.0, 4.8)
    ax_o, ax_d = fig.subplots(1, 2)
    any_delta = False
    for i, L in enumerate(bank.labels):
        h = np.asarray(history.get(L, []), dtype=float)
        if h.size == 0:
            continue
        h = h / (n_demos.get(L, 1) * n_samples)
        it = np.arange(h.size)
        ax_o.plot(it, h, color=colors[i], linewidth=1.1, marker=".", markersize=3)
        ax_o.annotate(L, (it[-1], h[-1]), xytext=(3, 0), textcoords="offset points",
                      fontsize=7, color=colors[i], va="center")
        delta = np.diff(h)
        pos = delta > 0
        if np.any(pos):
            any_delta = True
            ax_d.plot(it[1:][pos], delta[pos], color=colors[i], linewidth=1.0, marker=".",
                      markersize=3)
            j = np.flatnonzero(pos)[-1]
            ax_d.annotate(L, (it[1:][j], delta[j]), xytext=(3, 0), textcoords="offset points",
                          fontsize=7, color=colors[i], va="center")
    ax_o.set_xlabel("EM iteration")
    ax_o.set_ylabel("objective per sample [nats]")
    ax_o.set_title("HSMM training objective (log-likelihood + prior) / samples", fontsize=10)
    ax_o.grid(alpha=0.3)
    ax_d.set_xlabel("EM iteration")
    ax_d.set_ylabel("increase per sample [nats]")
    ax_d.set_title("objective increase per iteration", fontsize=10)
    if any_delta:
        ax_d.set_yscale("log")
    if tol is not None:
        ax_d.axhline(tol, color="black", linestyle="--", linewidth=1.0,
                     label=f"stopping tolerance {tol:g}")
        ax_d.legend(fontsize=8, loc="upper right")
    ax_d.grid(alpha=0.3, which="both")
    converged = bank.training.get("converged", {})
    stopped = [L for L in bank.labels if L in converged and not converged[L]]
    note = f"; stopped at max_iter: {''.join(stopped)}" if stopped else ""
    fig.suptitle(f"EM training of {len(bank.labels)} letters ({bank.data.get('name', '?')})"
                 f"{note}", fontsize=12)
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# Everything
# --------------------------------------------------------------------------------------------
def write_figures(bank: Bank, dataset: Dataset, outdir: str | os.PathLike,
                  letters: Sequence[str] | None = None) -> list[Path]:
    """Write every figure as PNG into ``outdir``.

    Files: ``fig4_gmm_alphabet.png``, ``fig5_hsmm_<L>.png`` and ``segments_<L>.png`` for each
    of ``letters``, ``training.png`` and ``motion_tree.png`` (:mod:`teleseg.viz.tree`).

    Parameters
    ----------
    bank : Bank
    dataset : Dataset
        The data ``bank`` was trained on (same labels, dt and dimensions), used to draw the
        demonstrations.
    outdir : path-like
        Created if missing.
    letters : sequence of str, optional
        Letters for the per-letter figures. Default: those of :data:`DEFAULT_LETTERS` that the
        bank has (its first label if it has none of them).

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    ValueError
        ``dataset`` does not match ``bank``, or a requested letter is not in the bank.
    """
    check_dataset(bank, dataset)
    if letters is None:
        letters = [L for L in DEFAULT_LETTERS if L in bank.labels] or [bank.labels[0]]
    else:
        letters = list(letters)
        missing = [L for L in letters if L not in bank.labels]
        if missing:
            raise ValueError(f"letters {missing} are not in the bank (it has "
                             f"{''.join(bank.labels)})")
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [plot_gmm_alphabet(bank, dataset, out / "fig4_gmm_alphabet.png")]
    for L in letters:
        paths.append(plot_hsmm_letter(bank, dataset, L, out / f"fig5_hsmm_{L}.png"))
        paths.append(plot_segments(bank, dataset, L, out / f"segments_{L}.png"))
    paths.append(plot_training(bank, out / "training.png"))
    from .tree import plot_motion_tree

    paths.append(plot_motion_tree(bank, out / "motion_tree.png"))  # Fig. 8 right
    return paths
