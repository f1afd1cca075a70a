"""Seeded random splits: the measurement without the paper's one split (issue 12, section 2).

Beside the paper's split (the first :data:`~.splits.N_TRAIN` demonstrations of each letter
train), :func:`random_splits` draws ``n`` splits of the same size: per letter, a seeded random
choice of ``N_TRAIN`` demonstrations trains, the rest are held out. Each split trains and
calibrates its own bank (on its training demonstrations only), and teleseg and the baselines
recognize its held-out demonstrations, clean and with the paper's noise, at every fraction.

:func:`split_records` gives one record per method x condition x fraction with
``split = "random"``: ``recognition_error`` is the mean over the splits, ``ci_low`` and
``ci_high`` its 95 % Student-t interval over them (the splits are the replicates), clipped to
[0, 1]; ``recognition_error_by_split`` lists each split's error.

>>> from teleseg.data.generator import generate_dataset
>>> ds = generate_dataset(letters="AB", n_demos=10, n_samples=50)
>>> train, test = random_split(ds, 8, seed=0, index=1)
>>> [train[L].n_demos for L in "AB"], [test[L].n_demos for L in "AB"]
([8, 8], [2, 2])
>>> r = split_records([[{"method": "teleseg", "condition": "clean", "fraction": 0.3,
...                      "prefix_samples": 60, "recognition_error": e}] for e in (.1, .2, .3)])
>>> r[0]["split"], round(r[0]["recognition_error"], 3), r[0]["ci_low"] < 0.2 < r[0]["ci_high"]
('random', 0.2, True)
"""

from __future__ import annotations

import numpy as np

from ...data.dataset import Dataset
from .splits import N_TRAIN

N_RANDOM_SPLITS = 5
"""Random splits of a full run."""
QUICK_RANDOM_SPLITS = 2
"""Random splits of a ``--quick`` run (the layout, not the statistics)."""


def random_split(ds: Dataset, n_train: int = N_TRAIN, seed: int = 0,
                 index: int = 0) -> tuple[Dataset, Dataset]:
    """Split ``index`` of ``seed``: per letter ``n_train`` demonstrations drawn without
    replacement for training (in their original order), the rest held out."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7919, int(index)]))
    train, test = {}, {}
    for L in ds.labels:
        d = ds[L]
        if d.n_demos <= n_train:
            raise ValueError(f"label {L!r}: {d.n_demos} demonstrations, none left to hold out "
                             f"after {n_train}")
        pick = np.sort(rng.choice(d.n_demos, n_train, replace=False))
        rest = np.setdiff1d(np.arange(d.n_demos), pick)
        train[L], test[L] = d.subset(pick), d.subset(rest)
    return (Dataset(f"{ds.name}[random {seed}/{index}]", train),
            Dataset(f"{ds.name}[random {seed}/{index} held out]", test))


def can_split(ds: Dataset, n_train: int = N_TRAIN) -> bool:
    return all(ds[L].n_demos > n_train for L in ds.labels)


def split_records(per_split: list[list[dict]]) -> list[dict]:
    """The mean over splits, with its 95 % Student-t interval, per method x condition x
    fraction (``per_split``: each split's held-out length records)."""
    from scipy.stats import t as student_t

    n = len(per_split)
    by: dict[tuple, list] = {}
    for recs in per_split:
        for r in recs:
            key = (r["method"], r["condition"], r["fraction"], r["prefix_samples"])
            by.setdefault(key, []).append(r["recognition_error"])
    out = []
    for (method, cond, f, t), errs in by.items():
        if len(errs) != n:  # a method some split did not run
            continue
        e = np.asarray(errs, dtype=float)
        mean = float(e.mean())
        half = float(student_t.ppf(0.975, n - 1) * e.std(ddof=1) / np.sqrt(n)) if n > 1 \
            else float("nan")
        out.append({"method": method, "split": "random", "condition": cond, "fraction": f,
                    "prefix_samples": t, "n_splits": n, "recognition_error": mean,
                    "ci_low": max(0.0, mean - half), "ci_high": min(1.0, mean + half),
                    "recognition_error_by_split": [float(v) for v in e]})
    return out


def random_splits(splits: list, quick: bool, seed: int, jobs: int, start_method: str,
                  log=print, calibrations=None) -> tuple[list[dict], dict]:
    """Run the random ``splits`` (``(train, test)`` each, :func:`random_split`); returns the
    ``split = "random"`` records and the meta data (per split: its calibration and timings).
    ``calibrations``: per split, a future of its calibration (:func:`~.runner.
    calibrations_ahead` of the same training sets), else each split is calibrated in its
    turn."""
    import time

    from .runner import run

    n_splits = len(splits)
    per_split, meta = [], {"n_splits": n_splits, "n_train": N_TRAIN, "splits": []}
    t0 = time.perf_counter()
    for i, (train, test) in enumerate(splits):
        res = run(train, {"heldout": test}, quick, seed, jobs, log=lambda *a: None,
                  start_method=start_method, lean=True,
                  calibrations=None if calibrations is None else calibrations[i])
        per_split.append([r for r in res["records"] if r["split"] == "heldout"])
        m = res["meta"]
        meta["splits"].append({"index": i, "duration_scales": m["duration_scales"],
                               "temperatures": m["temperatures"], "dofs": m["dofs"],
                               "timings": m["timings"]})
        log(f"random split {i + 1}/{n_splits}: {m['timings']['total_s']:.0f} s")
    meta["total_s"] = time.perf_counter() - t0
    return split_records(per_split), meta


def union(train: Dataset, test: Dataset) -> Dataset:
    """Every demonstration of the paper's split again, training ones first (the order of the
    data set: ``union(*ds.split(n))`` is ``ds``)."""
    from ...data.dataset import Demos

    out = {}
    for L in train.labels:
        a, b = train[L], test[L]
        pen = None if a.pen is None or b.pen is None else np.concatenate([a.pen, b.pen])
        out[L] = Demos(L, np.concatenate([a.pos, b.pos]), a.dt, a.sources + b.sources, pen)
    return Dataset(train.name.split("[")[0], out)
