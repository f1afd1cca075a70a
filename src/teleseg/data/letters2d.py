"""Loader for pbdlib's 2Dletters: one MATLAB file per capital letter.

Each ``X.mat`` holds ``demos``, a (1, N) object array of structs with ``pos``, ``vel`` and ``acc``
fields of shape (2, 200): positions in cm, derivatives computed with ``dt = 0.01 s``. We keep
only the positions and recompute derivatives from them with whatever ``dt`` the caller wants
(:mod:`teleseg.data.features`), so the paper's 60 Hz timing is one argument away.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .dataset import DataError, Dataset, Demos

LETTERS = tuple("ABCDEFGHIJKLMNOPQRSTUVWXYZ")
FILE_DT = 0.01
"""Time step (s) with which the 2Dletters files computed their ``vel`` and ``acc`` fields."""

ENV_VAR = "TELESEG_DATA"


def load_letter_file(path: str | os.PathLike, dt: float = FILE_DT) -> Demos:
    """Read one ``X.mat`` file into :class:`Demos` with label ``X``."""
    from scipy.io import loadmat

    path = Path(path)
    label = path.stem
    try:
        mat = loadmat(path)
    except Exception as exc:  # scipy raises several types for a bad file
        raise DataError(f"{path}: not a readable MATLAB file ({exc})") from exc
    if "demos" not in mat:
        names = sorted(k for k in mat if not k.startswith("__"))
        raise DataError(f"{path}: no 'demos' variable (has {names})")
    demos = mat["demos"]
    arrays, sources = [], []
    for j in range(demos.shape[-1]):
        try:
            pos = np.asarray(demos[0, j]["pos"][0, 0], dtype=float)
        except (ValueError, IndexError, KeyError) as exc:
            raise DataError(f"{path}: demo {j} has no 'pos' field") from exc
        if pos.ndim != 2 or pos.shape[0] != 2:
            raise DataError(f"{path}: demo {j} pos has shape {pos.shape}, expected (2, n)")
        if not np.all(np.isfinite(pos)):
            raise DataError(f"{path}: demo {j} contains NaN or inf")
        arrays.append(pos.T)
        sources.append(f"{path.name}#{j}")
    lengths = {a.shape[0] for a in arrays}
    if len(lengths) != 1:
        raise DataError(f"{path}: demos of different lengths {sorted(lengths)}")
    return Demos(label, np.stack(arrays), float(dt), tuple(sources))


def load_2dletters(root: str | os.PathLike | None = None, letters=LETTERS,
                   dt: float = FILE_DT) -> Dataset:
    """Load the 2Dletters data set from ``root``.

    ``root`` defaults to ``$TELESEG_DATA``, then to the cache that ``teleseg data fetch`` fills.

    Returns
    -------
    Dataset with labels ``letters``; ``ds[L].pos`` has shape (n_demos, 200, 2) in cm.
    """
    root = resolve_root(root)
    out = {}
    for L in letters:
        f = root / f"{L}.mat"
        if not f.is_file():
            raise DataError(f"{f}: missing (run `teleseg data fetch` or set {ENV_VAR})")
        out[L] = load_letter_file(f, dt)
    return Dataset("2Dletters", out)


def resolve_root(root: str | os.PathLike | None) -> Path:
    if root is not None:
        return Path(root)
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env)
    from .fetch import default_cache_dir

    return default_cache_dir()


def available(root: str | os.PathLike | None = None) -> bool:
    """True when every letter file is present under ``root`` (or the default places)."""
    try:
        r = resolve_root(root)
    except Exception:
        return False
    return all((r / f"{L}.mat").is_file() for L in LETTERS)
