"""One way to name a data set on the command line or in a bank: a *data spec*.

=====================  ==========================================================================
spec                   meaning
=====================  ==========================================================================
``generated``          the embedded generator (:mod:`teleseg.data.generator`), seed 0
``generated:SEED``     the generator with another seed
``2dletters``          pbdlib's 2Dletters from ``$TELESEG_DATA`` or the ``teleseg data fetch``
                       cache
``DIR``                a folder: 2Dletters files (``A.mat`` ...) if it holds them, else the CSV
                       folder format of :mod:`teleseg.data.folder`
=====================  ==========================================================================
"""

from __future__ import annotations

from pathlib import Path

from . import letters2d
from .dataset import DataError, Dataset


def load_dataset(spec: str, dt: float | None = None, n_samples: int = 200,
                 n_demos: int = 10, letters=None) -> Dataset:
    """Load the data set named by ``spec`` (see the module docstring).

    ``dt`` overrides the time step (e.g. ``1/60`` for the paper's timing); ``n_samples`` is the
    resampling length of CSV folders and generated data; ``n_demos`` the generator's count;
    ``letters``: the generator makes only these (each letter is seeded on its own, so they are
    the same as in the whole set; default all; ignored by the other sources).
    """
    s = spec.strip()
    low = s.lower()
    if low == "generated" or low.startswith("generated:"):
        from .generator import generate_dataset

        seed = 0
        if ":" in s:
            try:
                seed = int(s.split(":", 1)[1])
            except ValueError:
                raise DataError(f"data spec {spec!r}: seed must be an integer") from None
        from .generator import LETTERS

        return generate_dataset(LETTERS if letters is None else letters, n_demos=n_demos,
                                n_samples=n_samples, dt=0.01 if dt is None else dt, seed=seed)
    file_dt = letters2d.FILE_DT if dt is None else dt
    if low == "2dletters":
        return letters2d.load_2dletters(None, dt=file_dt)
    root = Path(s).expanduser()
    if not root.exists():
        raise DataError(f"data spec {spec!r}: no such folder (and not 'generated' or "
                        f"'2dletters')")
    if letters2d.available(root):
        return letters2d.load_2dletters(root, dt=file_dt)
    from .folder import load_folder

    return load_folder(root, n_samples=n_samples, dt=dt)


def default_spec() -> str:
    """``2dletters`` where the files are on this machine, else ``generated``."""
    return "2dletters" if letters2d.available() else "generated"
