"""The data containers every loader returns.

A :class:`Dataset` maps a label (``"A"`` .. ``"Z"`` for letters) to a :class:`Demos` block: the
demonstrations of that label resampled to one common number of samples, so that a block is one
dense array. Units are centimetres and seconds throughout; the time step ``dt`` is data, not a
constant, because the 2Dletters files were differentiated with ``dt = 0.01 s`` while the
reference paper's timing assumes 60 Hz (``dt = 1/60 s``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np


class DataError(ValueError):
    """Bad input data: the message names the file (or label) and the problem."""


@dataclass(frozen=True)
class Demos:
    """All demonstrations of one label.

    Attributes
    ----------
    label : str
    pos : array, shape (n_demos, n_samples, n_dims)
        Pen positions in cm.
    dt : float
        Time step between samples in seconds.
    sources : tuple of str, length n_demos
        Where each demonstration came from (file name, file#index, or generator seed).
    pen : array of bool, shape (n_demos, n_samples), or None
        Pen down (True) / up (False) for multi-stroke drawings; None means always down.
    """

    label: str
    pos: np.ndarray
    dt: float
    sources: tuple[str, ...]
    pen: np.ndarray | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.pos, dtype=float)
        if pos.ndim != 3:
            raise DataError(f"label {self.label!r}: pos must have shape "
                            f"(n_demos, n_samples, n_dims), got {pos.shape}")
        if pos.shape[0] == 0:
            raise DataError(f"label {self.label!r}: no demonstrations")
        if not np.all(np.isfinite(pos)):
            raise DataError(f"label {self.label!r}: positions contain NaN or inf")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise DataError(f"label {self.label!r}: dt must be a positive number, got {self.dt}")
        if len(self.sources) != pos.shape[0]:
            raise DataError(f"label {self.label!r}: {len(self.sources)} sources for "
                            f"{pos.shape[0]} demonstrations")
        if self.pen is not None and np.shape(self.pen) != pos.shape[:2]:
            raise DataError(f"label {self.label!r}: pen has shape {np.shape(self.pen)}, "
                            f"expected {pos.shape[:2]}")
        object.__setattr__(self, "pos", pos)

    @property
    def n_demos(self) -> int:
        return self.pos.shape[0]

    @property
    def n_samples(self) -> int:
        return self.pos.shape[1]

    @property
    def n_dims(self) -> int:
        return self.pos.shape[2]

    @property
    def duration(self) -> float:
        """Duration of one demonstration in seconds."""
        return (self.n_samples - 1) * self.dt

    def subset(self, index) -> Demos:
        """The demonstrations picked by ``index`` (slice, int array or list)."""
        idx = np.arange(self.n_demos)[index]
        idx = np.atleast_1d(idx)
        return Demos(self.label, self.pos[idx], self.dt, tuple(self.sources[i] for i in idx),
                     None if self.pen is None else self.pen[idx])

    def with_dt(self, dt: float) -> Demos:
        """The same samples, re-interpreted at another time step (e.g. 60 Hz for the paper)."""
        return Demos(self.label, self.pos, float(dt), self.sources, self.pen)


@dataclass(frozen=True)
class Dataset:
    """Demonstrations of several labels, all at the same ``dt`` and number of dimensions."""

    name: str
    letters: dict[str, Demos] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.letters:
            raise DataError(f"data set {self.name!r}: no labels")
        dts = {d.dt for d in self.letters.values()}
        dims = {d.n_dims for d in self.letters.values()}
        if len(dts) > 1:
            raise DataError(f"data set {self.name!r}: mixed time steps {sorted(dts)}")
        if len(dims) > 1:
            bad = {k: d.n_dims for k, d in self.letters.items()}
            raise DataError(f"data set {self.name!r}: mixed dimensions {bad}")

    @property
    def labels(self) -> list[str]:
        return sorted(self.letters)

    @property
    def dt(self) -> float:
        return next(iter(self.letters.values())).dt

    def __getitem__(self, label: str) -> Demos:
        try:
            return self.letters[label]
        except KeyError:
            raise KeyError(f"data set {self.name!r} has no label {label!r}; "
                           f"it has {', '.join(self.labels)}") from None

    def __iter__(self):
        return iter(self.labels)

    def __len__(self) -> int:
        return len(self.letters)

    def split(self, n_train: int) -> tuple[Dataset, Dataset]:
        """Per label, demonstrations ``0..n_train-1`` and the rest (the paper's held-out split)."""
        train, test = {}, {}
        for k, d in self.letters.items():
            if d.n_demos <= n_train:
                raise DataError(f"label {k!r}: {d.n_demos} demonstrations, cannot hold out "
                                f"any after {n_train} for training")
            train[k] = d.subset(slice(0, n_train))
            test[k] = d.subset(slice(n_train, None))
        return Dataset(self.name + f"[:{n_train}]", train), Dataset(self.name + f"[{n_train}:]",
                                                                     test)

    def with_dt(self, dt: float) -> Dataset:
        return Dataset(self.name, {k: d.with_dt(dt) for k, d in self.letters.items()})

    def fingerprint(self) -> str:
        """SHA-256 over labels, dt and the position arrays: identifies the training data."""
        h = hashlib.sha256()
        for k in self.labels:
            d = self.letters[k]
            h.update(k.encode())
            h.update(np.float64(d.dt).tobytes())
            h.update(np.asarray(d.pos.shape, dtype=np.int64).tobytes())
            h.update(np.ascontiguousarray(d.pos, dtype="<f8").tobytes())
        return h.hexdigest()
