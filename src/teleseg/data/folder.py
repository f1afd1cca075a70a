"""Load your own demonstrations from a folder of CSV files.

Layout
------
::

    ROOT/
        <label>/            one folder per label (gesture, letter, ...), named after the label
            <name>.csv      one demonstration per file; any name ending in ``.csv``
            ...
        <label>/
            ...

* Every non-hidden sub-folder of ``ROOT`` is a label; labels are sorted by name. Folders and
  files whose name starts with ``.`` are ignored, as are files that do not end in ``.csv``
  (case-insensitive) and anything nested deeper than ``ROOT/<label>/``. A ``.csv`` file directly
  in ``ROOT`` is an error (it belongs in a label folder).
* Within a label, files are taken in sorted name order; demonstration ``i`` of the label is the
  ``i``-th file. ``Demos.sources`` holds each file's path relative to ``ROOT`` (``"A/01.csv"``).

File format
-----------
Comma-separated, UTF-8 (a byte-order mark is tolerated). The first line is a header naming the
columns; names are case-insensitive and surrounding spaces are ignored. Blank lines and lines
starting with ``#`` are skipped. Every data line must have as many fields as the header.

``x``, ``y`` (required)
    Pen position in centimetres.
``t`` (optional)
    Time in seconds, strictly increasing.
``pen`` (optional)
    ``1`` while the pen is down (drawing), ``0`` while it is up (moving between the strokes of
    a multi-stroke drawing). A file without ``pen`` is drawn with the pen down throughout.

Other columns are ignored. Every value of a used column must be a finite number (no empty
cells, ``nan`` or ``inf``), and a file needs at least 2 data lines. Example::

    t,x,y,pen
    0.00,-3.1,4.0,1
    0.01,-3.0,3.8,1
    0.02,-2.9,3.5,0

Resampling
----------
Models need every demonstration of a label to have the same number of samples, so each file is
resampled to ``n_samples`` points:

* with a ``t`` column, **by time**: a uniform grid from the first to the last time stamp,
  positions linearly interpolated, ``pen`` taken from the latest sample at or before each grid
  time;
* without ``t``, **by arc length**: points equally spaced along the path (pen-up moves count as
  path too), positions linearly interpolated, repeated points collapsed, ``pen`` taken from the
  latest sample at or before each point along the path. A path of zero length (all points equal)
  is an error.

Time step of the result (``Dataset.dt``): the ``dt`` argument if given; otherwise, if **every**
file of the data set has a ``t`` column, the mean over all files of
``(t[-1] - t[0]) / (n_samples - 1)``; otherwise ``0.01`` s (:data:`DEFAULT_DT`, the time step of
the 2Dletters files). Pass ``dt`` explicitly when you know your recording rate.

If no file of a label has a ``pen`` column, that label's ``Demos.pen`` is ``None``; otherwise it
is a boolean array (files of that label without ``pen`` count as pen down throughout).

Problems with the input raise :class:`~teleseg.data.dataset.DataError` whose message names the
file or folder (and the line, for a bad value) and what is wrong.

:func:`write_folder` writes a :class:`~teleseg.data.dataset.Dataset` in this format (columns
``t,x,y`` and ``pen`` when the label has pen data, ``t = i * dt``), so that
``load_folder(root, n_samples=ds[label].n_samples)`` reads it back unchanged.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .dataset import DataError, Dataset, Demos

POS_COLUMNS = ("x", "y")
"""Position columns, in order; the loader is written for any number of them."""
TIME_COLUMN = "t"
PEN_COLUMN = "pen"
DEFAULT_DT = 0.01
"""Time step (s) used when neither ``dt`` nor a ``t`` column in every file gives one."""


@dataclass
class _Raw:
    """One file as read: samples in file order."""

    source: str
    pos: np.ndarray  # (n, n_dims)
    t: np.ndarray | None  # (n,)
    pen: np.ndarray | None  # (n,) bool


def _hidden(p: Path) -> bool:
    return p.name.startswith(".")


def _is_csv(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() == ".csv" and not _hidden(p)


def read_csv_demo(path: str | os.PathLike, source: str | None = None) -> _Raw:
    """Read one demonstration file (no resampling). Raises DataError naming ``path``."""
    path = Path(path)
    source = source or path.name
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            lines = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from exc

    numbered = [(i + 1, row) for i, row in enumerate(lines)
                if any(c.strip() for c in row) and not row[0].lstrip().startswith("#")]
    if not numbered:
        raise DataError(f"{path}: empty file (expected a header line such as 'x,y')")
    header_line, header = numbered[0]
    names = [c.strip().lower() for c in header]
    used = [*POS_COLUMNS, TIME_COLUMN, PEN_COLUMN]
    for name in used:
        if names.count(name) > 1:
            raise DataError(f"{path}: line {header_line}: column {name!r} appears "
                            f"{names.count(name)} times")
    missing = [c for c in POS_COLUMNS if c not in names]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)} in header line "
                        f"{header_line} (found: {', '.join(names) or 'nothing'}); "
                        f"required: {', '.join(POS_COLUMNS)}")
    cols = {c: names.index(c) for c in used if c in names}
    rows = numbered[1:]
    if not rows:
        raise DataError(f"{path}: no data lines after the header")
    if len(rows) < 2:
        raise DataError(f"{path}: only 1 sample, need at least 2")

    values = {c: np.empty(len(rows)) for c in cols}
    for k, (line_no, row) in enumerate(rows):
        if len(row) != len(names):
            raise DataError(f"{path}: line {line_no}: {len(row)} fields, header has "
                            f"{len(names)}")
        for c, j in cols.items():
            cell = row[j].strip()
            try:
                v = float(cell)
            except ValueError:
                raise DataError(f"{path}: line {line_no}: column {c!r}: "
                                f"{cell!r} is not a number") from None
            if not math.isfinite(v):
                raise DataError(f"{path}: line {line_no}: column {c!r}: value {cell!r} is "
                                f"not finite")
            values[c][k] = v

    pos = np.stack([values[c] for c in POS_COLUMNS], axis=1)
    t = values.get(TIME_COLUMN)
    if t is not None:
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            k = int(bad[0])
            raise DataError(f"{path}: line {rows[k + 1][0]}: column 't' is not strictly "
                            f"increasing ({t[k]:g} then {t[k + 1]:g})")
    pen = values.get(PEN_COLUMN)
    if pen is not None:
        bad = np.flatnonzero((pen != 0) & (pen != 1))
        if bad.size:
            k = int(bad[0])
            raise DataError(f"{path}: line {rows[k][0]}: column 'pen' must be 0 (up) or "
                            f"1 (down), got {pen[k]:g}")
        pen = pen.astype(bool)
    return _Raw(source, pos, t, pen)


def _resample_by_time(raw: _Raw, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    t = raw.t
    grid = np.linspace(t[0], t[-1], n)  # the last point is t[-1] exactly
    pos = np.stack([np.interp(grid, t, raw.pos[:, d]) for d in range(raw.pos.shape[1])], axis=1)
    pen = None
    if raw.pen is not None:
        idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
        pen = raw.pen[idx]
    return pos, pen


def _resample_by_arc_length(raw: _Raw, n: int, path: Path) -> tuple[np.ndarray,
                                                                   np.ndarray | None]:
    seg = np.linalg.norm(np.diff(raw.pos, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    if not total > 0:
        raise DataError(f"{path}: path has zero length (all points are equal) and there is no "
                        f"'t' column to resample by time")
    grid = np.linspace(0.0, total, n)
    # Collapse repeated points so the interpolation abscissa is strictly increasing.
    keep = np.concatenate([[True], seg > 0])
    xp = cum[keep]
    pos = np.stack([np.interp(grid, xp, raw.pos[keep, d]) for d in range(raw.pos.shape[1])],
                   axis=1)
    pen = None
    if raw.pen is not None:
        idx = np.clip(np.searchsorted(cum, grid, side="right") - 1, 0, len(cum) - 1)
        pen = raw.pen[idx]
    return pos, pen


def resample(raw: _Raw, n_samples: int, path: Path | None = None) -> tuple[np.ndarray,
                                                                          np.ndarray | None]:
    """Positions (n_samples, n_dims) and pen (n_samples,) or None, as the module describes."""
    if raw.t is not None:
        return _resample_by_time(raw, n_samples)
    return _resample_by_arc_length(raw, n_samples, path or Path(raw.source))


def load_folder(root: str | os.PathLike, n_samples: int = 200, dt: float | None = None,
                min_demos: int = 1) -> Dataset:
    """Load ``ROOT/<label>/*.csv`` into a :class:`Dataset` named after the folder.

    See the module documentation for the format, the resampling and how ``dt`` is chosen.

    Parameters
    ----------
    root : folder with one sub-folder per label.
    n_samples : number of samples every demonstration is resampled to (>= 2).
    dt : time step (s) of the result; default from the ``t`` columns or 0.01 s.
    min_demos : every label must have at least this many files.
    """
    root = Path(root)
    if int(n_samples) != n_samples or n_samples < 2:
        raise ValueError(f"n_samples must be an integer >= 2, got {n_samples!r}")
    n_samples = int(n_samples)
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number, got {dt!r}")
    if not root.exists():
        raise DataError(f"{root}: folder does not exist")
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")

    stray = sorted(p.name for p in root.iterdir() if _is_csv(p))
    if stray:
        raise DataError(f"{root}: CSV file(s) {', '.join(stray)} directly in the data folder; "
                        f"put each demonstration in a folder named after its label, "
                        f"e.g. {root / 'A' / stray[0]}")
    label_dirs = sorted((p for p in root.iterdir() if p.is_dir() and not _hidden(p)),
                        key=lambda p: p.name)
    if not label_dirs:
        raise DataError(f"{root}: no label folders (expected {root}/<label>/<name>.csv)")

    raws: dict[str, list[_Raw]] = {}
    for d in label_dirs:
        files = sorted((p for p in d.iterdir() if _is_csv(p)), key=lambda p: p.name)
        if not files:
            raise DataError(f"{d}: label folder {d.name!r} has no .csv files")
        if len(files) < min_demos:
            raise DataError(f"{d}: label {d.name!r} has {len(files)} demonstration(s), "
                            f"needs at least {min_demos} (min_demos)")
        raws[d.name] = [read_csv_demo(f, f.relative_to(root).as_posix()) for f in files]

    all_raws = [r for rs in raws.values() for r in rs]
    if dt is None:
        if all(r.t is not None for r in all_raws):
            dt = float(np.mean([(r.t[-1] - r.t[0]) / (n_samples - 1) for r in all_raws]))
        else:
            dt = DEFAULT_DT

    letters = {}
    for label, rs in raws.items():
        pos, pens = [], []
        for r in rs:
            q, pen = resample(r, n_samples, root / r.source)
            pos.append(q)
            pens.append(pen)
        pen_arr = None
        if any(p is not None for p in pens):
            pen_arr = np.stack([np.ones(n_samples, bool) if p is None else p for p in pens])
        letters[label] = Demos(label, np.stack(pos), float(dt), tuple(r.source for r in rs),
                               pen_arr)
    name = root.resolve().name or str(root)
    return Dataset(name, letters)


def _fmt(v: float) -> str:
    return repr(float(v))


def write_folder(dataset: Dataset, root: str | os.PathLike) -> Path:
    """Write ``dataset`` as ``root/<label>/NNN.csv`` with columns ``t,x,y`` (and ``pen``).

    ``t = i * dt``; ``pen`` (1/0) is written for labels that have pen data. ``root`` must not
    exist or be an empty folder, so that no stale file gets mixed in. Returns ``root``.
    """
    root = Path(root)
    if root.exists():
        if not root.is_dir():
            raise DataError(f"{root}: exists and is not a folder")
        if any(root.iterdir()):
            raise DataError(f"{root}: folder is not empty; write into a new or empty folder")
    header = [TIME_COLUMN, *POS_COLUMNS]
    for label in dataset.labels:
        d = dataset[label]
        if d.n_dims != len(POS_COLUMNS):
            raise DataError(f"label {label!r}: {d.n_dims} dimensions, the CSV format has "
                            f"{len(POS_COLUMNS)} ({', '.join(POS_COLUMNS)})")
        if not label or label.startswith(".") or "/" in label or "\\" in label:
            raise DataError(f"label {label!r}: cannot be used as a folder name")
    root.mkdir(parents=True, exist_ok=True)
    for label in dataset.labels:
        d = dataset[label]
        folder = root / label
        folder.mkdir()
        width = max(3, len(str(d.n_demos - 1)))
        t = np.arange(d.n_samples) * d.dt
        for i in range(d.n_demos):
            with open(folder / f"{i:0{width}d}.csv", "w", encoding="utf-8", newline="") as f:
                w = csv.writer(f, lineterminator="\n")
                w.writerow(header + ([PEN_COLUMN] if d.pen is not None else []))
                for k in range(d.n_samples):
                    row = [_fmt(t[k]), *(_fmt(v) for v in d.pos[i, k])]
                    if d.pen is not None:
                        row.append("1" if d.pen[i, k] else "0")
                    w.writerow(row)
    return root
