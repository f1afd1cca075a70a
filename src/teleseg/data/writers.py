"""Simulated writers: the embedded letter generator with a style per writer.

2Dletters was drawn by one person, and so are the plain :mod:`teleseg.data.generator` letters
(one template, one kind of variability). This module draws the same letters by *N writers*,
each with a style of their own, ``k`` repetitions of every letter each: a data set for
developing and measuring recognition that must work for operators it has never seen
(:mod:`teleseg.bench.writers`). It stands for nothing real.

A writer's style (:class:`WriterStyle`, drawn once per writer)
--------------------------------------------------------------
``shift``         where on the canvas they write: U(-:data:`PLACEMENT_CM`, +) cm per axis
``size``          overall scale, log-normal (sd :data:`SIZE_LOG_SD`), clipped to
                  [:data:`SIZE_RANGE`]
``aspect``        width over height, log-normal (sd :data:`ASPECT_LOG_SD`); the x axis is
                  scaled by ``size * sqrt(aspect)``, the y axis by ``size / sqrt(aspect)``
``slant``         shear ``x += slant * y``, U(-:data:`SLANT`, +) (italic hands lean right)
``rotation``      degrees, N(0, :data:`ROTATION_SD_DEG`²)
``skew``          the speed profile of a stroke: the minimum-jerk law is run on the warped
                  time ``w(u) = u + skew u (1 - u)``, U(-:data:`SKEW`, +): a writer who
                  accelerates fast and brakes slowly has skew > 0 (the bell leans early)
``exponent``      how much longer a long stroke takes: duration ∝ length ** exponent
                  (:data:`generator.DURATION_EXPONENT` ± :data:`EXPONENT_SPREAD`)
``dwell``         longest rest at a corner, U(0, :data:`DWELL_MAX_S`) s
``rounding``      corner rounding, U(0, :data:`ROUNDING_MAX_S`) s: the time law and then
                  the path are smoothed with a Gaussian of that spread in time, so a pen
                  with rounding does not stop at corners and cuts them
``consistency``   how alike one writer's repetitions are: every per-repetition spread
                  (shape jitter, the small affine, durations, speed) is multiplied by it,
                  U(:data:`CONSISTENCY_RANGE`); small = a steady hand
``shapes``        besides the style, every writer draws each letter their own way: a smooth
                  displacement field drawn once per writer and letter (the generator's shape
                  jitter with sd :data:`WRITER_SHAPE_CM`), the same for all their repetitions

A repetition of letter ``X`` by writer ``w``
--------------------------------------------
the template (:func:`teleseg.data.generator.template`), plus the writer's own shape of ``X``,
plus a fresh shape jitter (sd ``JITTER_CM * REP_JITTER * consistency``), then the writer's
affine (size, aspect, slant, rotation) composed with a small one per repetition (scale, shear,
rotation spreads :data:`REP_SCALE`, :data:`REP_SHEAR`, :data:`REP_ROTATION_DEG` times
``consistency``), then the writer's placement plus a per-repetition shift (sd
:data:`REP_SHIFT_CM`); minimum-jerk timing between corners on the skewed time law (piece
durations ``TIME_SCALE_S * L ** exponent * exp(N(0, (DURATION_SPREAD * consistency)²))``),
rests at corners, rounding; resampled to ``n_samples`` uniformly in time, like the generator.

Seeds: writer ``w``'s style from ``SeedSequence([seed, 87, w])``, their shape of ``X`` from
``SeedSequence([seed, w, ord(X), 1])``, their repetitions of ``X`` from ``SeedSequence([seed,
w, ord(X), 2])``: a writer is the same whatever else is generated, and writer 12 of one data
set is writer 12 of any other with the same seed. Repetition ``r`` of ``X`` by writer ``w`` has
source ``"writer:X:seed<seed>:w<ww>#r<rr>"``.

In the CSV folder format (:func:`write_writers_folder`) the files are
``ROOT/<label>/w<ww>_r<rr>.csv``; :func:`writer_of` reads the writer back from a source: the
file name up to its first ``_`` (any folder whose files are named ``<writer>_<anything>.csv``
says who drew what; a file name without ``_`` is its own writer).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .dataset import DataError, Dataset, Demos
from .generator import (
    DURATION_EXPONENT,
    DURATION_SPREAD,
    JITTER_CM,
    LETTERS,
    SPEED_SPREAD,
    TIME_SCALE_S,
    _arclength,
    _build,
    _check_dt,
    _check_int,
    _check_letter,
    _min_jerk,
    shape_field,
)

__all__ = ["WriterStyle", "writer_style", "writer_letter", "generate_writers",
           "write_writers_folder", "writer_of", "writers_of"]

# --- style parameters (module docstring) -------------------------------------------------------
PLACEMENT_CM = 3.0
SIZE_LOG_SD = 0.15
SIZE_RANGE = (0.75, 1.33)
ASPECT_LOG_SD = 0.12
SLANT = 0.3
ROTATION_SD_DEG = 4.0
SKEW = 0.5
EXPONENT_SPREAD = 0.2
DWELL_MAX_S = 0.06
ROUNDING_MAX_S = 0.05
CONSISTENCY_RANGE = (0.5, 1.5)
WRITER_SHAPE_CM = 0.6
# --- per-repetition spreads (times the writer's consistency) ------------------------------------
REP_JITTER = 0.75
"""Share of the generator's shape jitter a repetition gets (times ``consistency``)."""
REP_SCALE = 0.04
REP_SHEAR = 0.03
REP_ROTATION_DEG = 2.0
REP_SHIFT_CM = 0.5

_FINE = 1000  # samples of the time law before rounding and resampling


@dataclass(frozen=True)
class WriterStyle:
    """One writer's hand (see the module docstring for each field)."""

    shift: tuple[float, float]
    size: float
    aspect: float
    slant: float
    rotation: float
    skew: float
    exponent: float
    dwell: float
    rounding: float
    consistency: float

    def linear(self) -> np.ndarray:
        """The writer's 2x2 map (rotation @ slant @ size and aspect), shape (2, 2)."""
        a = math.sqrt(self.aspect)
        ang = math.radians(self.rotation)
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        return rot @ np.array([[1.0, self.slant], [0.0, 1.0]]) @ np.diag(
            [self.size * a, self.size / a])

    def to_json(self) -> dict:
        d = asdict(self)
        d["shift"] = list(self.shift)
        return d


def writer_style(writer: int, seed: int = 0) -> WriterStyle:
    """Writer ``writer``'s style (deterministic for ``(seed, writer)``)."""
    writer = _check_int("writer", writer, 0)
    seed = _check_int("seed", seed, 0)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 87, writer]))
    shift = rng.uniform(-PLACEMENT_CM, PLACEMENT_CM, size=2)
    size = float(np.clip(math.exp(rng.normal(0.0, SIZE_LOG_SD)), *SIZE_RANGE))
    return WriterStyle(
        shift=(float(shift[0]), float(shift[1])), size=size,
        aspect=float(math.exp(rng.normal(0.0, ASPECT_LOG_SD))),
        slant=float(rng.uniform(-SLANT, SLANT)),
        rotation=float(rng.normal(0.0, ROTATION_SD_DEG)),
        skew=float(rng.uniform(-SKEW, SKEW)),
        exponent=float(DURATION_EXPONENT + rng.uniform(-EXPONENT_SPREAD, EXPONENT_SPREAD)),
        dwell=float(rng.uniform(0.0, DWELL_MAX_S)),
        rounding=float(rng.uniform(0.0, ROUNDING_MAX_S)),
        consistency=float(rng.uniform(*CONSISTENCY_RANGE)))



def _gauss_smooth(a: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return a
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(a, sigma, axis=0, mode="nearest")


def _repetition(letter: str, style: WriterStyle, own: np.ndarray, rng: np.random.Generator,
                n_samples: int) -> np.ndarray:
    base, stops = _build(letter)
    c = style.consistency
    path = base + own + shape_field(base, stops, rng, JITTER_CM * REP_JITTER * c)
    # the writer's affine composed with a small one of this repetition
    sx, sy = 1.0 + rng.normal(0.0, REP_SCALE * c, size=2)
    shear = rng.normal(0.0, REP_SHEAR * c)
    ang = math.radians(rng.normal(0.0, REP_ROTATION_DEG * c))
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    rep = rot @ np.array([[1.0, shear], [0.0, 1.0]]) @ np.diag([sx, sy])
    shift = np.asarray(style.shift) + rng.normal(0.0, REP_SHIFT_CM, size=2)
    path = path @ (style.linear() @ rep).T + shift

    # timing: minimum-jerk on the writer's skewed time law between stops, rests at corners
    s = _arclength(path)
    s_stop = s[list(stops)]
    lengths = np.diff(s_stop)
    speed = math.exp(rng.normal(0.0, SPEED_SPREAD * c))
    durations = (speed * TIME_SCALE_S * np.maximum(lengths, 1e-6) ** style.exponent
                 * np.exp(rng.normal(0.0, DURATION_SPREAD * c, size=len(lengths))))
    dwell = np.concatenate([rng.uniform(0.0, style.dwell, size=len(lengths) - 1), [0.0]])
    t_start = np.concatenate([[0.0], np.cumsum(durations + dwell)[:-1]])
    t_total = t_start[-1] + durations[-1]
    t = np.linspace(0.0, t_total, _FINE)
    i = np.clip(np.searchsorted(t_start, t, side="right") - 1, 0, len(lengths) - 1)
    u = np.clip((t - t_start[i]) / durations[i], 0.0, 1.0)
    w = u + style.skew * u * (1.0 - u)
    s_t = s_stop[i] + lengths[i] * _min_jerk(w)
    # rounding: a pen that does not stop at corners (time law) and so cuts them (path)
    sigma = style.rounding / (t_total / (_FINE - 1))
    s_t = _gauss_smooth(s_t, sigma)
    fine = np.column_stack([np.interp(s_t, s, path[:, 0]), np.interp(s_t, s, path[:, 1])])
    fine = _gauss_smooth(fine, sigma)
    tq = np.linspace(0.0, t_total, n_samples)
    return np.column_stack([np.interp(tq, t, fine[:, 0]), np.interp(tq, t, fine[:, 1])])


def writer_letter(letter: str, writer: int, n_reps: int = 5, n_samples: int = 200,
                  dt: float = 0.01, seed: int = 0, first_rep: int = 0,
                  style: WriterStyle | None = None) -> Demos:
    """Repetitions ``first_rep .. first_rep + n_reps - 1`` of ``letter`` by writer ``writer``
    (the same repetition is the same array whatever ``first_rep`` and ``n_reps``). ``style``
    replaces the writer's own (:func:`writer_style`): the same writer, the same letter shapes
    and random draws, another hand (e.g. ``dataclasses.replace(writer_style(w), slant=0.3)``)."""
    letter = _check_letter(letter)
    writer = _check_int("writer", writer, 0)
    n_reps = _check_int("n_reps", n_reps, 1)
    first_rep = _check_int("first_rep", first_rep, 0)
    n_samples = _check_int("n_samples", n_samples, 2)
    dt = _check_dt(dt)
    seed = _check_int("seed", seed, 0)
    if style is None:
        style = writer_style(writer, seed)
    elif not isinstance(style, WriterStyle):
        raise DataError(f"style must be a WriterStyle, got {type(style).__name__}")
    base, stops = _build(letter)
    own = shape_field(base, stops, np.random.default_rng(
        np.random.SeedSequence([seed, writer, ord(letter), 1])), WRITER_SHAPE_CM)
    rng = np.random.default_rng(np.random.SeedSequence([seed, writer, ord(letter), 2]))
    reps = [_repetition(letter, style, own, rng, n_samples)
            for _ in range(first_rep + n_reps)][first_rep:]
    sources = tuple(f"writer:{letter}:seed{seed}:w{writer:02d}#r{r:02d}"
                    for r in range(first_rep, first_rep + n_reps))
    return Demos(letter, np.stack(reps), dt, sources)


def generate_writers(writers: Iterable[int], n_reps: int = 5, letters: Iterable[str] = LETTERS,
                     n_samples: int = 200, dt: float = 0.01, seed: int = 0,
                     first_rep: int = 0) -> Dataset:
    """Every writer of ``writers`` draws every letter of ``letters`` ``n_reps`` times: one
    :class:`Dataset` (per label the writers one after the other, each with their repetitions
    in order); :func:`writers_of` tells whose each demonstration is."""
    writers = [_check_int("writer", w, 0) for w in writers]
    if not writers:
        raise DataError("writers is empty: ask for at least one writer")
    if isinstance(letters, str):
        letters = tuple(letters)
    letters = list(dict.fromkeys(letters))
    if not letters:
        raise DataError("letters is empty: ask for at least one letter")
    out = {}
    for L in letters:
        ds = [writer_letter(L, w, n_reps, n_samples, dt, seed, first_rep) for w in writers]
        out[L] = Demos(L, np.concatenate([d.pos for d in ds]), dt,
                       tuple(s for d in ds for s in d.sources))
    return Dataset(f"writers:seed{seed}", out)


def writer_of(source: str) -> str:
    """The writer of a demonstration, from its source: ``"w03"`` of
    ``"writer:A:seed0:w03#r01"`` and of a CSV file ``"A/w03_r01.csv"`` (the file name up to
    its first ``_``; a name without ``_`` is a writer of its own)."""
    if source.startswith("writer:"):
        return source.rsplit(":", 1)[1].split("#", 1)[0]
    name = source.replace("\\", "/").rsplit("/", 1)[-1]
    if name.lower().endswith(".csv"):
        name = name[:-4]
    return name.split("_", 1)[0]


def writers_of(demos: Demos) -> np.ndarray:
    """:func:`writer_of` of every demonstration of ``demos``, shape (n_demos,) of str."""
    return np.array([writer_of(s) for s in demos.sources])


def write_writers_folder(dataset: Dataset, root: str | os.PathLike) -> Path:
    """Write a :func:`generate_writers` data set as ``root/<label>/w<ww>_r<rr>.csv`` (columns
    ``t,x,y``, the CSV folder format of :mod:`teleseg.data.folder`). ``root`` must not exist
    or be empty."""
    root = Path(root)
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise DataError(f"{root}: exists and is not an empty folder; write into a new one")
    for L in dataset.labels:
        d = dataset[L]
        if d.n_dims != 2:
            raise DataError(f"label {L!r}: {d.n_dims} dimensions, the CSV format has 2")
        folder = root / L
        folder.mkdir(parents=True, exist_ok=True)
        t = np.arange(d.n_samples) * d.dt
        for i, src in enumerate(d.sources):
            name = src.rsplit(":", 1)[-1].replace("#", "_") if src.startswith("writer:") \
                else f"{i:03d}"
            with open(folder / f"{name}.csv", "w", encoding="utf-8", newline="") as f:
                w = csv.writer(f, lineterminator="\n")
                w.writerow(["t", "x", "y"])
                for k in range(d.n_samples):
                    w.writerow([repr(float(t[k])), repr(float(d.pos[i, k, 0])),
                                repr(float(d.pos[i, k, 1]))])
    return root
