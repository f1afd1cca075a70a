"""Shared fixtures: where the real data set is, and small seeded models."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# CI explores the same examples on every run (a property that fails there fails for everyone,
# reproducibly); a developer's run explores new ones each time
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

ROOT = Path(__file__).resolve().parents[1]


def letters_root() -> Path:
    env = os.environ.get("TELESEG_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data" / "2Dletters"


@pytest.fixture(scope="session")
def letters2d():
    """The real 2Dletters data set (skips where it is not on this machine)."""
    from teleseg.data.letters2d import available, load_2dletters

    root = letters_root()
    if not available(root):
        if os.environ.get("CI"):  # CI installs the data: a missing set is a failure there
            pytest.fail(f"2Dletters not found at {root} in CI (TELESEG_DATA)")
        pytest.skip(f"2Dletters not found at {root} (set TELESEG_DATA)")
    return load_2dletters(root)


def random_spd(rng: np.random.Generator, k: int, d: int, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(k, d, d))
    return scale * (a @ np.swapaxes(a, -1, -2) / d + 0.5 * np.eye(d))


@pytest.fixture(scope="session")
def small_data():
    """Generated letters, small enough to train in a fraction of a second."""
    from teleseg.data.generator import generate_dataset

    return generate_dataset(letters="ABCOPR", n_demos=6, n_samples=120, seed=1)


def cached_bank(name: str, train):
    """``train()``, or with ``TELESEG_TEST_BANK_CACHE`` set (bench/mutation.py) the bank saved
    there under ``name`` by the first test run that trained it."""
    cache = os.environ.get("TELESEG_TEST_BANK_CACHE")  # bench/mutation.py: trained once a run
    if not cache:
        return train()
    from teleseg.cloud.bank import load_bank, save_bank

    path = Path(cache) / f"{name}.tsb"
    if not path.exists():
        save_bank(train(), path)
    return load_bank(path)


@pytest.fixture(scope="session")
def small_bank(small_data):
    from teleseg.cloud.train import TrainConfig, train_bank

    return cached_bank("small_bank",
                       lambda: train_bank(small_data, TrainConfig(n_states=6, max_iter=15)))


@pytest.fixture(scope="session")
def clos_data():
    """Four generated letters (C L O S, 8 demonstrations) for the library's tests."""
    from teleseg.data.generator import generate_dataset

    return generate_dataset(letters="CLOS", n_demos=8, n_samples=100, seed=5, dt=1 / 60)


@pytest.fixture(scope="session")
def clos_bank(clos_data):
    """``teleseg.train`` on ``clos_data``'s first 6 demonstrations: calibrated, as a library
    user gets it (trained once for test_api and test_scaled_api)."""
    import teleseg

    return teleseg.train(clos_data, n_train=6, n_states=6)


@pytest.fixture(scope="session")
def live_bank_file(tmp_path_factory):
    """The live tests' bank file: five generated letters (B C L O S) at 60 Hz, eight
    demonstrations each (:func:`teleseg.bench.fuzz.small_bank`, what the fuzz and fault
    benches run on), trained once per test run for every live test file."""
    from teleseg.bench.fuzz import small_bank

    return small_bank(tmp_path_factory.mktemp("live-bank") / "bank.tsb")


@pytest.fixture(params=[True, False], ids=["kernel", "numpy"])
def kernel(request, monkeypatch):
    """The synthesis' compiled kernels (where numba imports) and its numpy code, in turn
    (``teleseg.synthesis.lqt.USE_KERNEL``)."""
    from teleseg.synthesis import lqt

    if request.param and not lqt._fast.available():
        pytest.skip("the compiled kernels need numba")
    monkeypatch.setattr(lqt, "USE_KERNEL", request.param)
    return request.param
