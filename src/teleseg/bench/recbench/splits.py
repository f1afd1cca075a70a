"""Data, splits and the paper's sensor noise of the recognition benchmark.

The paper's split trains on the first :data:`N_TRAIN` demonstrations of each letter and tests on
the rest (``heldout``) and on the training ones (``insample``); the test sets carry clean
features and :data:`N_DRAWS` seeded draws of the paper's uniform sensor noise.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...data.dataset import DataError, Dataset
from ...data.features import features

N_TRAIN = 8
N_DRAWS = 3
NOISE_HALF_WIDTH = {"pos": 2.0, "vel": 20.0, "acc": 0.0}
"""Half-widths ``a`` of the uniform sensor noise ``U(-a, a)`` per feature kind (cm, cm/s, cm/s²)."""
QUICK_LETTERS = 5
SPLITS = ("heldout", "insample")
CONDITIONS = ("clean", "noisy")
REPO_ROOT = Path(__file__).resolve().parents[4]


def default_data_root() -> Path:
    from ...data.letters2d import ENV_VAR, available, resolve_root

    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env)
    beside = REPO_ROOT.parent / "shared" / "data" / "2Dletters"
    if available(beside):
        return beside
    return resolve_root(None)


@dataclass
class TestSet:
    """One split's test sequences: clean and noisy features, labels, demo positions."""

    name: str
    y: np.ndarray  # (N,) letter index into the bank
    pos: np.ndarray  # (N, T, n_dims) clean positions
    state: np.ndarray  # (N, T, 2 n_dims) clean [pos, vel] (synthesis start states)
    x_clean: np.ndarray  # (N, T, D)
    x_noisy: np.ndarray  # (N_DRAWS, N, T, D)

    def x(self, condition: str) -> np.ndarray:
        return self.x_clean if condition == "clean" else self.x_noisy.reshape(
            (-1,) + self.x_clean.shape[1:])

    def labels(self, condition: str) -> np.ndarray:
        return self.y if condition == "clean" else np.tile(self.y, self.x_noisy.shape[0])

    def demos(self, condition: str) -> np.ndarray:
        n = len(self.y)
        return np.arange(n) if condition == "clean" else np.tile(np.arange(n),
                                                                 self.x_noisy.shape[0])

    def n(self, condition: str) -> int:
        return len(self.labels(condition))


def paper_sensor(kinds, n_dims: int):
    """The paper's noisy sensor, :data:`NOISE_HALF_WIDTH`, as the Remote models it."""
    from ...recognition.online import SensorNoise

    return SensorNoise.uniform(kinds, n_dims, **NOISE_HALF_WIDTH)


def make_test_set(name: str, ds: Dataset, labels: list[str], kinds, rng) -> TestSet:
    ys, pos = [], []
    for L in ds.labels:
        if L not in labels:
            raise DataError(f"test label {L!r} is not among the training labels "
                            f"{''.join(labels)}")
        ys.append(np.full(ds[L].n_demos, labels.index(L)))
        pos.append(ds[L].pos)
    lens = {p.shape[1] for p in pos}
    if len(lens) != 1:
        raise DataError(f"{name}: labels have different numbers of samples {sorted(lens)}")
    y = np.concatenate(ys)
    pos = np.concatenate(pos)
    x = features(pos, ds.dt, kinds)
    state = features(pos, ds.dt, ("pos", "vel"))
    a = paper_sensor(kinds, pos.shape[-1]).half_widths
    noisy = x[None] + rng.uniform(-1.0, 1.0, (N_DRAWS,) + x.shape) * a
    return TestSet(name, y, pos, state, x, noisy)


def load_data(args) -> tuple[Dataset, dict[str, Dataset], str]:
    """Training data set and the test data set of each split."""
    from ...data.folder import load_folder
    from ...data.sources import load_dataset

    if args.train is not None:
        train = load_folder(args.train)
        test = load_folder(args.test)
        source = f"--train {args.train} --test {args.test}"
    else:
        root = Path(args.data) if args.data is not None else default_data_root()
        if root.is_dir() and any(root.iterdir()):
            ds = load_dataset(str(root))
            source = str(root)
        elif args.quick:
            from ...data.generator import generate_dataset

            ds = generate_dataset(letters="ABCDE", n_demos=N_TRAIN + 3, n_samples=200)
            source = "generated (no data found at " + str(root) + ")"
        else:
            raise DataError(f"no data at {root}: pass --data DIR, --train/--test, or set "
                            f"TELESEG_DATA (or run `teleseg data fetch`)")
        train, test = ds.split(N_TRAIN)
    if args.quick:
        keep = train.labels[:QUICK_LETTERS]
        train = Dataset(train.name, {L: train[L] for L in keep})
        test = Dataset(test.name, {L: test[L] for L in test.labels if L in keep})
    return train, {"heldout": test, "insample": train}, source


def prefix_lengths(fractions, T: int) -> np.ndarray:
    return np.array([int(np.floor(f * T + 0.5)) for f in fractions])
