"""``teleseg bench recognition``: the paper's Fig. 7, recognition and synthesis error against the
length of the partial trajectory, with a commit-rule trade-off and two baselines.

Usage::

    teleseg bench recognition [--data DIR | --train DIR --test DIR] [--quick] [--seed N]
                              [--json PATH] [--csv PATH] [--out DIR] [--jobs N]

Protocol
--------
* **Data and splits.** ``--data DIR`` (default ``$TELESEG_DATA``, else ``../shared/data/2Dletters``
  beside the repository, else the ``teleseg data fetch`` cache; a folder of 2Dletters ``.mat``
  files or of the CSV folder format): demonstrations ``0..7`` of each letter train the models
  (``Dataset.split(8)``), the rest are the **held-out** test set (``heldout``: 132 demos for
  2Dletters); the **in-sample** set (``insample``) is the training demonstrations themselves.
  ``--train DIR --test DIR``: two CSV folders (:mod:`teleseg.data.folder`, 200 samples per
  demonstration); held-out is ``--test``, in-sample ``--train``. Every model is trained on the
  clean training demonstrations only: the bank with :func:`teleseg.cloud.train.train_bank` and
  the default :class:`~teleseg.cloud.train.TrainConfig`.
* **Conditions.** ``clean``: features (pos+vel by :func:`teleseg.data.features.features` at the
  data's ``dt``) of the clean positions. ``noisy``: the same features plus iid uniform noise,
  ``U(-2, 2)`` cm on every position feature and ``U(-20, 20)`` cm/s on every velocity feature
  (:data:`NOISE_HALF_WIDTH`), :data:`N_DRAWS` = 3 seeded draws per test demonstration (seed
  ``--seed``, one ``SeedSequence`` child per split); every method sees the same noisy samples.
* **Partial lengths.** Fractions ``f`` = 0, 0.05, .., 1 (quick: :data:`QUICK_FRACTIONS`); the prefix
  of a demo of ``T`` samples is its first ``t = floor(f T + 1/2)`` samples. With ``t = 0`` there is
  no data: recognition is the (uniform) prior, and the errors are *defined* as the expected
  errors of a uniformly random guess, ``1 - 1/L`` (top-1) and ``1 - min(3, L)/L`` (top-3) for all
  methods; synthesis error is undefined (null) at ``t = 0`` (no observed state to start from) and
  at ``t = T`` (nothing left to generate).

Methods
-------
``teleseg``
    :func:`teleseg.recognition.LetterFilter` over all letters, batched over the test sequences
    (uniform prior). ``clean``: no sensor noise model; ``noisy``: ``SensorNoise.uniform(kinds,
    pos=2, vel=20)`` (the Remote knows its sensor). Temperature, emission degrees of freedom and
    duration scale per sensor from :func:`teleseg.recognition.calibrate.calibrate_temperature`
    (2-fold cross-validation on the training demonstrations only; ``meta.temperatures``,
    ``meta.dofs``, ``meta.duration_scales``).
``teleseg-noiseaware-on-clean``
    the noise-aware filter on the clean condition (what assuming noise costs); no synthesis.
``hmmlearn``
    ``hmmlearn.hmm.GaussianHMM`` per letter, ``n_components = bank.n_states``, full covariance,
    left-to-right (``startprob = [1, 0, ..]``, stay-or-next transitions, zeros kept by EM), started
    from teleseg's time-sliced means/covariances with teleseg's covariance prior as
    ``covars_prior`` (as ``bench/train_bench.py``), ``n_iter = TrainConfig.max_iter``; trained on
    the clean training demonstrations. A prefix is classified by the largest ``score``. For speed
    the prefix log-likelihoods come from one forward pass per letter per sequence: hmmlearn's
    ``_hmmc.forward_log(startprob, transmat, log_frameprob)`` returns the whole forward lattice
    ``log p(x_1..t, z_t = k)``, whose log-sum-exp over ``k`` at row ``t - 1`` is exactly
    ``score(x[:t])`` (that is how ``score`` computes it); checked on a few prefixes every run
    (``meta.checks.hmmlearn_prefix_vs_score_max_abs``).
``hmmlearn-noiseaware``
    (``noisy`` only) the same models with the sensor's noise covariance added to every state's
    covariance, like teleseg's noise model.
``dtw``
    1-nearest-neighbour dynamic time warping against every training demonstration, open end (the
    prefix may match any beginning of a training demonstration), step pattern ``asymmetric`` of
    dtw-python (every prefix sample is matched once, the reference advances 0, 1 or 2 samples per
    prefix sample; the distance is normalised by the prefix length, so open-end matching needs no
    other normalisation), Euclidean local distance on ``[pos, s * vel]`` with ``s`` = std of the
    training positions / std of the training velocities (pooled over axes; ``meta.dtw_vel_scale``,
    about 0.1 s for 2Dletters: a velocity of 10 cm/s weighs like 1 cm). A letter's distance is its
    nearest demonstration's; top-3 ranks letters by that. For speed the cumulative cost matrix of
    the full query against each reference is computed once, vectorised over queries and
    references (row ``i`` of the asymmetric recursion depends on row ``i - 1`` only), and the
    open-end distance of every prefix ``t`` is the minimum of row ``t - 1``, which equals
    ``dtw(x[:t], y, step_pattern=asymmetric, open_end=True).distance`` of dtw-python (checked on
    a few pairs every run when dtw-python is installed: ``meta.checks.dtw_vs_dtw_python_max_abs``).
    Queries and references are taken every :data:`DTW_STRIDE` samples (every 2nd; 4th in quick
    mode) to keep the cost (queries x references x T^2 cells) within budget; the prefix of ``t``
    samples is the strided prefix of ``(t - 1) // stride + 1`` samples.

Metrics
-------
Per method x split x condition x fraction: **recognition error** (eq. 17: share of test sequences
whose most likely letter is wrong), **top-3 error**, and for ``teleseg`` the **synthesis error**
(eq. 18): for the most likely letter at the prefix, :func:`teleseg.synthesis.reference.synthesize`
from that letter's filter state (``LetterFilter.alpha()`` at the prefix end: the recognizer's
belief, with its calibrated durations) with the letter's fitted HSMM (as the Edge synthesizes:
the sharpened durations are the recognizer's only), starting at the
demo's last observed *clean* feature state ``[pos, vel]`` (sample ``t - 1``), over ``n_steps = T
- t`` samples; the error is the mean over generated samples of the L2 distance (cm) between the
synthesized positions (samples ``1..T-t``) and the demo's true positions ``t..T-1``. Its mean over
all sequences, over those recognised correctly and over those recognised wrongly (Fig. 7 III).
A synthesis costs 1-2 ms, so in the ``noisy`` condition it is computed for the first
:data:`SYNTH_DRAWS` noise draw(s) of every demo only (``--synth-draws``, 0-3; recognition uses all
draws; the correct/wrong split then refers to those draws' recognition).
Also the first fraction where the recognition error is below 10 % and below 1 %.

**Commit rules** (per method x split x condition): ``window`` rules, the paper's (the same top
letter for ``W`` consecutive samples, :class:`teleseg.recognition.CommitRule` with ``window=W``)
for ``W`` in :data:`WINDOWS`, and ``threshold`` rules (``window=W`` and the top letter's
posterior at least ``threshold`` at the commit sample) for :data:`THRESHOLDS` x
:data:`THRESHOLD_WINDOWS` (not for ``dtw``, which has no posterior). Reported: share of
sequences with a wrong commit and with no commit by the end, wrong commits among commits, and
the median (and mean) commit point in % of the letter (commit sample / T, over the sequences
that committed). Computed vectorised; equal to stepping ``CommitRule`` (tested).

Outputs
-------
Printed: the markdown table, the commit summary and PASS/FAIL lines of the targets, and the wall
time. ``--out DIR``: ``recognition_bench.md`` (tables + targets), ``recognition_bench.csv`` and
``recognition_bench_commit.csv`` (the records below), ``recognition_bench.json``, and figures
``fig7_II_<split>.png`` (recognition error and synthesis error against length, like Fig. 7 II) and
``fig7_III_<split>.png`` (synthesis error, correct vs wrong recognition, like Fig. 7 III).
``--csv PATH``: the length records to ``PATH`` and the commit records to ``PATH`` with
``_commit`` before the suffix (the tempo study's records are in the JSON and the markdown).
``--json PATH``: one JSON object::

    {"schema": "teleseg.recognition_bench/1",
     "meta": {...},          # data set, sizes, fractions, seed, timings, checks, settings
     "records": [...],       # one per method x split x condition x fraction
     "commit": [...],        # one per method x split x condition x rule
     "tempo": [...],         # one per tempo x duration scale x fraction (tempo study)
     "tempo_commit": [...],  # one per tempo x duration scale x tempo model (tempo study)
     "targets": [...]}       # {"name", "passed", "value", "limit", "detail"}

``records`` keys: ``method``, ``split`` (``heldout``/``insample``), ``condition``
(``clean``/``noisy``), ``fraction`` (0.0-1.0), ``prefix_samples`` (``t``), ``n_sequences``,
``recognition_error``, ``top3_error``, ``synthesis_error``, ``synthesis_error_correct``,
``synthesis_error_wrong`` (cm; null where undefined: baselines, ``t = 0``, ``t = T``, or no such
sequence), ``n_correct``, ``n_wrong``, ``recognition_error_ci_lo`` and
``recognition_error_ci_hi`` (95 % percentile bootstrap interval, :data:`N_BOOTSTRAP`
resamples of the test demonstrations, each with all of its noise draws; seeded by ``--seed``).
``commit`` keys: ``method``, ``split``, ``condition``,
``rule`` (``window``/``threshold``), ``window``, ``threshold`` (null for window rules),
``n_sequences``, ``wrong_commit_share``, ``no_commit_share``, ``wrong_among_commits``,
``median_commit_pct``, ``mean_commit_pct`` (null without commits).
``tempo`` keys: ``method``, ``split``, ``condition`` (``teleseg``, ``heldout``, ``clean``),
``tempo``, ``duration_scale``, ``tempo_model`` (``fixed``: the models of the demonstrations'
tempo; ``adapted``: the Remote's tempo adaptation), ``tempo_estimate_median`` (the median over
the letters of the tempo they were recognized at), ``fraction``, ``prefix_samples``,
``n_sequences``, ``recognition_error``. ``tempo_commit`` keys: the same up to
``tempo_estimate_median``, then ``window`` and ``threshold`` of the calibrated commit rule
(:func:`teleseg.recognition.calibrated_rule`, with the clean sensor's calibrated temperature,
which was calibrated with the calibrated durations: the fitted durations' row uses it too),
``n_sequences``, ``wrong_commit_share`` (of all letters), ``no_commit_share``,
``wrong_among_commits`` and ``median_commit_pct`` (null without commits).

**Tempo study.** The 2Dletters demonstrations are all resampled to 200 samples, so their timing
is far more alike than a live operator's, and the calibration may sharpen the durations
(``meta.duration_scales``). The held-out clean demonstrations are replayed at the speeds
:data:`TEMPOS` (:func:`teleseg.data.features.retimed`: a 1.25x faster letter in 160
samples) and recognized by the
clean recognizer with its calibrated duration scale and with the fitted durations (scale 1), at
:data:`TEMPO_FRACTIONS` of each replayed letter: what the sharper timing costs when an operator
draws faster or slower than the demonstrations. And what the Remote does about it
(:mod:`teleseg.recognition.tempo`): the calibrated recognizer once more, now with the models of
the tempo estimated from the letters drawn before (an operator who draws every held-out letter
at that speed, in an order seeded by ``--seed``; the first letter at tempo 1). For each, also
what the protocols live on: the calibrated commit rule's wrong commits and commit point.

Targets (PASS/FAIL lines; the exit status is 1 if one fails, except with ``--quick``):
teleseg's held-out recognition error at every length from 20 % no worse than the better of
``hmmlearn`` and ``dtw``, in both conditions; noisy held-out error <= 0.10 at 30 %, <= 0.03 at
50 %, <= 0.005 at 100 %; with the best commit rule (held-out, noisy: the earliest median commit
point among the rules with <= 1 % wrong commits among commits) median commit point <= 45 %;
held-out clean synthesis error with the correct letter <= 1.56 / 1.33 / 0.93 cm at 30 / 50 / 70 %.

``--quick``: 5 letters, fractions :data:`QUICK_FRACTIONS`, hmmlearn with 5 EM iterations, DTW
every 4th sample; falls back to the embedded generator when no 2Dletters data is found; exits 0
whatever the targets say. Work is spread over ``--jobs`` processes (default: up to 2), BLAS pinned
to one thread each.
"""

# ruff: noqa: E402
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy; main() also applies threadpool_limits(1)

import contextlib
import csv
import json
import logging
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data.dataset import DataError, Dataset
from ..data.features import features, retimed
from .baselines import hmmlearn_models

SCHEMA = "teleseg.recognition_bench/1"
N_TRAIN = 8
N_DRAWS = 3
SYNTH_DRAWS = 1
"""Noise draws per demo whose synthesis error is computed in the noisy condition (budget)."""
NOISE_HALF_WIDTH = {"pos": 2.0, "vel": 20.0, "acc": 0.0}
"""Half-widths ``a`` of the uniform sensor noise ``U(-a, a)`` per feature kind (cm, cm/s, cm/s²)."""
FRACTIONS = tuple(round(0.05 * i, 2) for i in range(21))
QUICK_FRACTIONS = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
QUICK_LETTERS = 5
WINDOWS = (10, 20, 30, 40, 50, 60)
THRESHOLDS = (0.9, 0.99, 0.999, 0.9999)
THRESHOLD_WINDOWS = (1, 5)
DTW_STRIDE = 2
QUICK_DTW_STRIDE = 4
TABLE_FRACTIONS = (0.2, 0.3, 0.5, 0.7, 1.0)
SYNTH_TABLE_FRACTIONS = (0.3, 0.5, 0.7)
TEMPOS = (0.8, 0.9, 1.0, 1.1, 1.25)
"""Speeds at which the tempo study replays the held-out clean demonstrations (1.25: a quarter
faster, in 200 / 1.25 = 160 samples)."""
QUICK_TEMPOS = (0.8, 1.0, 1.25)
TEMPO_FRACTIONS = (0.3, 0.5, 0.7)

SPLITS = ("heldout", "insample")
CONDITIONS = ("clean", "noisy")
METHODS = ("teleseg", "teleseg-noiseaware-on-clean", "hmmlearn", "hmmlearn-noiseaware", "dtw")
TARGET_NOISY = {0.3: 0.10, 0.5: 0.03, 1.0: 0.005}
TARGET_SYNTH = {0.3: 1.56, 0.5: 1.33, 0.7: 0.93}
TARGET_WRONG_COMMITS = 0.01
TARGET_MEDIAN_COMMIT_PCT = 45.0
TELESEG_CHUNK = 48
HMMLEARN_CHUNK = 256
DTW_CHUNK = 96

REPO_ROOT = Path(__file__).resolve().parents[3]


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------
def default_data_root() -> Path:
    from ..data.letters2d import ENV_VAR, available, resolve_root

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
    from ..recognition.online import SensorNoise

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
    from ..data.folder import load_folder
    from ..data.sources import load_dataset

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
            from ..data.generator import generate_dataset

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


# --------------------------------------------------------------------------------------------
# Shared state of the worker processes (set before the pool forks)
# --------------------------------------------------------------------------------------------
_G: dict = {}


def prefix_lengths(fractions, T: int) -> np.ndarray:
    return np.array([int(np.floor(f * T + 0.5)) for f in fractions])


@dataclass
class Chunk:
    """Per-sequence results of one method on a slice of one split x condition."""

    key: tuple  # (method, split, condition)
    lo: int
    pred: np.ndarray  # (M, F) most likely letter at each prefix (-1 at t = 0)
    rank: np.ndarray  # (M, F) number of letters ranked above the true one
    synth: np.ndarray | None  # (M, F) synthesis error (nan where undefined)
    top: np.ndarray  # (M, T) most likely letter after every sample
    ptop: np.ndarray | None  # (M, T) its posterior
    extra: dict


def _rank_of_true(score: np.ndarray, y: np.ndarray, larger_is_better: bool = True):
    true = score[np.arange(len(y)), y][:, None]
    if larger_is_better:
        return (score > true).sum(-1)
    return (score < true).sum(-1)


def _teleseg_task(key, lo, hi, noise_aware: bool, synth_n: int) -> Chunk:
    """teleseg on sequences ``lo:hi``; synthesis for the sequences with index < ``synth_n``."""
    from ..recognition.online import LetterFilter
    from ..synthesis.lqt import LQTError
    from ..synthesis.reference import synthesize

    _, split, cond = key
    bank, ts = _G["bank"], _G["tests"][split]
    X = ts.x(cond)[lo:hi]
    y = ts.labels(cond)[lo:hi]
    demo = ts.demos(cond)[lo:hi]
    M, T, _ = X.shape
    tl = _G["prefix_lengths"]
    F = len(tl)
    noise = paper_sensor(bank.kinds, bank.n_dims) if noise_aware else None
    cal = _G["calibrations"]["noisy" if noise_aware else "clean"]
    f = LetterFilter.from_bank(bank.with_calibration(cal), noise, batch_shape=(M,))
    params = [bank.hsmm[i] for i in range(len(bank.labels))]
    pred = np.full((M, F), -1)
    rank = np.full((M, F), -1)
    synth = synth_n > lo
    syn = np.full((M, F), np.nan) if synth_n > 0 else None
    top = np.empty((M, T), dtype=np.int16)
    ptop = np.empty((M, T))
    want: dict[int, list[int]] = {}
    for i, t in enumerate(tl):
        want.setdefault(int(t), []).append(i)
    ar = np.arange(M)
    failures = 0
    t_synth = 0.0
    for t in range(T):
        r = f.update(X[:, t])
        top[:, t] = r.top
        ptop[:, t] = r.posterior[ar, r.top]
        n = t + 1
        if n not in want:
            continue
        rk = _rank_of_true(r.log_likelihood, y)
        alpha = f.alpha() if synth and n < T else None
        t0 = time.perf_counter()
        errs = np.full(M, np.nan)
        if alpha is not None:
            for m in range(min(M, synth_n - lo)):
                L = int(r.top[m])
                d = demo[m]
                try:
                    tr = synthesize(params[L], alpha[m, L], T - n, ts.state[d, n - 1], bank.dt,
                                    kinds=bank.kinds)
                except (LQTError, ValueError):
                    failures += 1
                    continue
                errs[m] = np.linalg.norm(tr.positions[1:] - ts.pos[d, n:], axis=-1).mean()
        t_synth += time.perf_counter() - t0
        for i in want[n]:
            pred[:, i] = r.top
            rank[:, i] = rk
            if syn is not None:
                syn[:, i] = errs
    return Chunk(key, lo, pred, rank, syn, top, ptop,
                 {"synth_failures": failures, "synth_s": t_synth})


def _tempo_task(tempo: float, duration_scale: float, adapt: bool = False,
                seed: int = 0) -> dict:
    """The clean calibrated recognizer (with ``duration_scale`` in place of the calibrated
    one) on the held-out demonstrations replayed at ``tempo``; with ``adapt`` also the
    Remote's tempo adaptation (:class:`teleseg.recognition.TempoTracker`): an operator draws
    every demonstration at ``tempo``, one after the other in a seeded order, and each letter is
    recognized with the models of the tempo estimated from the letters before it (the first at
    tempo 1)."""
    from ..recognition.commit import calibrated_rule
    from ..recognition.online import recognize_batch
    from ..recognition.tempo import TempoTracker

    t0 = time.process_time()
    bank, ts = _G["bank"], _G["tests"]["heldout"]
    x = features(retimed(ts.pos, tempo), bank.dt, bank.kinds)
    n, T = x.shape[:2]
    dof = _G["calibrations"]["clean"]["dof"]
    cut = prefix_lengths(TEMPO_FRACTIONS, T)
    at = [int(t) - 1 for t in cut] + [T - 1]  # the fractions, then the whole letter
    tau = _G["calibrations"]["clean"]["temperature"]
    rule = calibrated_rule()
    runs_by_tempo = {}

    def at_tempo(est: float) -> np.ndarray:
        """(n, fractions + 3) under the models of tempo ``est``: the top letter at each cut
        (the argmax of the prefix log-likelihoods, uniform prior), at the whole letter, and
        the calibrated commit rule's letter and commit sample. Filtering is per sequence, so
        one batch per tempo gives every letter's."""
        if est not in runs_by_tempo:
            r = recognize_batch(bank.recognition_hsmm(duration_scale, tempo=est), x,
                                temperature=tau, dof=np.inf if dof is None else dof)
            top = r.log_likelihood.argmax(-1)
            ptop = r.posterior.max(-1)
            letter, when = commit_points(top, ptop, rule.window, rule.threshold)
            runs_by_tempo[est] = np.column_stack([top[:, at], letter, when])
        return runs_by_tempo[est]

    runs = {"fixed": at_tempo(1.0)}
    estimates = np.ones(n)
    if adapt:
        tracker = TempoTracker(bank.expected_lengths)
        got = np.empty_like(runs["fixed"])
        for j in np.random.default_rng(seed).permutation(n):
            estimates[j] = tracker.tempo
            got[j] = at_tempo(tracker.tempo)[j]
            tracker.observe(int(got[j, len(cut)]), T)  # the letter as recognized at pen-up
        runs["adapted"] = got
    out, commits = [], []
    for model, res in runs.items():
        est = estimates if model == "adapted" else np.ones(n)
        key = {"method": "teleseg", "split": "heldout", "condition": "clean", "tempo": tempo,
               "duration_scale": duration_scale, "tempo_model": model,
               "tempo_estimate_median": float(np.median(est))}
        out += [dict(key, fraction=f, prefix_samples=int(t), n_sequences=n,
                     recognition_error=float(np.mean(res[:, i] != ts.y)))
                for i, (f, t) in enumerate(zip(TEMPO_FRACTIONS, cut, strict=True))]
        letter, when = res[:, -2], res[:, -1]
        done = when > 0
        commits.append(dict(key, window=rule.window, threshold=rule.threshold, n_sequences=n,
                            wrong_commit_share=float(np.mean(done & (letter != ts.y))),
                            no_commit_share=float(np.mean(~done)),
                            wrong_among_commits=float(np.mean(letter[done] != ts.y[done]))
                            if done.any() else None,
                            median_commit_pct=float(np.median(100.0 * when[done] / T))
                            if done.any() else None))
    return {"records": out, "commits": commits, "cpu_s": time.process_time() - t0}


def _hmmlearn_fit_task(m: int, n_iter: int, tol_per_sample: float, reg: float):
    from .baselines import fit_hmmlearn

    logging.getLogger("hmmlearn").setLevel(logging.ERROR)
    model = fit_hmmlearn(_G["train_x"][m], _G["bank"].n_states, reg, n_iter, tol_per_sample)
    return (model.startprob_.copy(), model.transmat_.copy(), model.means_.copy(),
            model.covars_.copy(), int(model.monitor_.iter))


def hmmlearn_prefix_loglik(models, X: np.ndarray) -> np.ndarray:
    """Prefix log-likelihoods ``log p(x_1..t | letter)`` of every sequence, (M, T, L), from one
    forward pass per letter per sequence (row t - 1 equals ``model.score(x[:t])``)."""
    from hmmlearn import _hmmc
    from scipy.special import logsumexp

    M, T, D = X.shape
    out = np.empty((M, T, len(models)))
    flat = X.reshape(M * T, D)
    for j, model in enumerate(models):
        logf = model._compute_log_likelihood(flat).reshape(M, T, -1)
        fwd = np.empty_like(logf)
        for m in range(M):
            fwd[m] = _hmmc.forward_log(model.startprob_, model.transmat_, logf[m])[1]
        out[:, :, j] = logsumexp(fwd, axis=-1)
    return out


def _hmmlearn_task(key, lo, hi, params, noise_aware: bool) -> Chunk:
    _, split, cond = key
    bank, ts = _G["bank"], _G["tests"][split]
    X = ts.x(cond)[lo:hi]
    y = ts.labels(cond)[lo:hi]
    nv = None
    if noise_aware:
        nv = paper_sensor(bank.kinds, bank.n_dims).variances
    models = hmmlearn_models(params, nv)
    lp = hmmlearn_prefix_loglik(models, X)  # (M, T, L)
    M, T, L = lp.shape
    tl = _G["prefix_lengths"]
    F = len(tl)
    pred = np.full((M, F), -1)
    rank = np.full((M, F), -1)
    top = lp.argmax(-1)
    best = lp.max(-1, keepdims=True)
    post = np.exp(lp - best)
    post /= post.sum(-1, keepdims=True)
    ptop = np.take_along_axis(post, top[..., None], -1)[..., 0]
    for i, t in enumerate(tl):
        if t > 0:
            pred[:, i] = top[:, t - 1]
            rank[:, i] = _rank_of_true(lp[:, t - 1], y)
    extra = {}
    if lo == 0:  # check the lattice against score on a few prefixes
        diffs = []
        for m in range(min(2, M)):
            for t in (1, T // 3, T):
                for j in (int(y[m]), (int(y[m]) + 1) % L):
                    diffs.append(abs(models[j].score(X[m, :t]) - lp[m, t - 1, j]))
        extra["score_check"] = float(max(diffs))
    return Chunk(key, lo, pred, rank, None, top.astype(np.int16), ptop, extra)


def dtw_prefix_costs(Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Open-end asymmetric DTW cost of every prefix of every query against every reference.

    ``Q`` (M, n, d) queries, ``R`` (P, m, d) references -> (M, n, P): entry ``[q, i, p]`` is
    ``dtw(Q[q, :i + 1], R[p], step_pattern=asymmetric, open_end=True).distance`` of
    dtw-python (Euclidean local distance): ``g[i, j] = d(i, j) + min(g[i-1, j], g[i-1, j-1],
    g[i-1, j-2])``, ``g[0, 0] = d(0, 0)``, ``g[0, j > 0] = inf``; the open-end distance of prefix
    ``i + 1`` is ``min_j g[i, j]``.
    """
    Q = np.asarray(Q, dtype=np.float32)
    R = np.asarray(R, dtype=np.float32)
    M, n, d = Q.shape
    P, m, _ = R.shape
    Rf = R.reshape(P * m, d)
    rr = (Rf * Rf).sum(-1)
    out = np.empty((M, n, P), dtype=np.float32)
    g = None
    for i in range(n):
        q = Q[:, i]
        d2 = (q * q).sum(-1)[:, None] + rr[None] - 2.0 * (q @ Rf.T)
        np.maximum(d2, 0.0, out=d2)
        dist = np.sqrt(d2, out=d2).reshape(M, P, m)
        if g is None:
            g = np.full((M, P, m), np.inf, dtype=np.float32)
            g[..., 0] = dist[..., 0]
        else:
            best = g.copy()
            np.minimum(best[..., 1:], g[..., :-1], out=best[..., 1:])
            np.minimum(best[..., 2:], g[..., :-2], out=best[..., 2:])
            g = np.add(best, dist, out=best)
        out[:, i] = g.min(-1)
    return out


def _dtw_task(key, lo, hi) -> Chunk:
    _, split, cond = key
    ts = _G["tests"][split]
    stride, scale = _G["dtw_stride"], _G["dtw_scale"]
    refs, ref_y = _G["dtw_refs"], _G["dtw_ref_y"]
    n_letters = len(_G["bank"].labels)
    X = ts.x(cond)[lo:hi]
    y = ts.labels(cond)[lo:hi]
    M, T, _ = X.shape
    Q = X[:, ::stride] * scale
    cost = dtw_prefix_costs(Q, refs)  # (M, n, P)
    cls = np.full(cost.shape[:2] + (n_letters,), np.inf, dtype=np.float32)
    for j in range(n_letters):
        sel = ref_y == j
        if sel.any():
            cls[..., j] = cost[..., sel].min(-1)
    rows = (np.arange(1, T + 1) - 1) // stride  # strided prefix of every full prefix
    top = cls.argmin(-1)[:, rows]
    tl = _G["prefix_lengths"]
    F = len(tl)
    pred = np.full((M, F), -1)
    rank = np.full((M, F), -1)
    for i, t in enumerate(tl):
        if t > 0:
            r = rows[t - 1]
            pred[:, i] = top[:, t - 1]
            rank[:, i] = _rank_of_true(cls[:, r], y, larger_is_better=False)
    return Chunk(key, lo, pred, rank, None, top.astype(np.int16), None, {})


def dtw_check(n_pairs: int = 3) -> float | None:
    """Max |difference| between :func:`dtw_prefix_costs` and dtw-python on a few pairs."""
    try:
        from dtw import asymmetric, dtw
    except ImportError:
        return None
    ts = _G["tests"]["heldout"]
    stride, scale, refs = _G["dtw_stride"], _G["dtw_scale"], _G["dtw_refs"]
    Q = ts.x("noisy")[:n_pairs, ::stride] * scale
    R = refs[::max(1, len(refs) // n_pairs)][:n_pairs]
    cost = dtw_prefix_costs(Q, R)
    n = Q.shape[1]
    diffs = []
    for q in range(len(Q)):
        for p in range(len(R)):
            for i in (2, n // 4, n // 2, n - 1):
                ref = dtw(Q[q, :i + 1].astype(float), R[p].astype(float),
                          step_pattern=asymmetric, open_end=True, distance_only=True).distance
                diffs.append(abs(ref - float(cost[q, i, p])) / max(1.0, abs(ref)))
    return float(max(diffs))


# --------------------------------------------------------------------------------------------
# Commit rules
# --------------------------------------------------------------------------------------------
def commit_points(top: np.ndarray, ptop: np.ndarray | None, window: int,
                  threshold: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :class:`~teleseg.recognition.CommitRule` over sequences.

    ``top`` (M, T) most likely letter after each sample, ``ptop`` (M, T) its posterior. Returns
    the committed letter (-1: none) and the number of samples seen at the commit (0: none).
    """
    M, T = top.shape
    run = np.zeros(M, dtype=int)
    prev = np.full(M, -1)
    when = np.zeros(M, dtype=int)
    letter = np.full(M, -1)
    for t in range(T):
        cur = top[:, t]
        run = np.where(cur == prev, run + 1, 1)
        prev = cur
        ok = (run >= window) & (when == 0)
        if threshold is not None:
            ok &= ptop[:, t] >= threshold
        when[ok] = t + 1
        letter[ok] = cur[ok]
    return letter, when


def commit_rules(has_posterior: bool) -> list[tuple[str, int, float | None]]:
    rules = [("window", w, None) for w in WINDOWS]
    if has_posterior:
        rules += [("threshold", w, th) for th in THRESHOLDS for w in THRESHOLD_WINDOWS]
    return rules


def commit_records(method, split, cond, top, ptop, y) -> list[dict]:
    out = []
    T = top.shape[1]
    for rule, w, th in commit_rules(ptop is not None):
        letter, when = commit_points(top, ptop, w, th)
        done = when > 0
        wrong = done & (letter != y)
        pct = 100.0 * when[done] / T
        n = len(y)
        out.append({
            "method": method, "split": split, "condition": cond, "rule": rule, "window": w,
            "threshold": th, "n_sequences": int(n),
            "wrong_commit_share": float(wrong.sum() / n),
            "no_commit_share": float((~done).sum() / n),
            "wrong_among_commits": float(wrong.sum() / done.sum()) if done.any() else None,
            "median_commit_pct": float(np.median(pct)) if done.any() else None,
            "mean_commit_pct": float(np.mean(pct)) if done.any() else None,
        })
    return out


def best_rule(recs: list[dict]) -> dict | None:
    """Earliest median commit point among rules with <= 1 % wrong commits among commits."""
    ok = [r for r in recs if r["wrong_among_commits"] is not None
          and r["wrong_among_commits"] <= TARGET_WRONG_COMMITS]
    if not ok:
        return None
    return min(ok, key=lambda r: (r["median_commit_pct"], r["no_commit_share"]))


# --------------------------------------------------------------------------------------------
# Aggregation
# --------------------------------------------------------------------------------------------
def _merge(chunks: list[Chunk]) -> dict:
    chunks = sorted(chunks, key=lambda c: c.lo)
    cat = {name: np.concatenate([getattr(c, name) for c in chunks])
           for name in ("pred", "rank", "top")}
    cat["synth"] = None if chunks[0].synth is None else np.concatenate([c.synth
                                                                        for c in chunks])
    cat["ptop"] = None if chunks[0].ptop is None else np.concatenate([c.ptop for c in chunks])
    return cat


def _mean_or_none(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


N_BOOTSTRAP = 2000
"""Bootstrap resamples of the test demonstrations for the error intervals."""


def bootstrap_ci(wrong: np.ndarray, groups: np.ndarray, seed: int = 0,
                 n_boot: int = N_BOOTSTRAP) -> np.ndarray:
    """95 % percentile intervals of error rates, resampling whole demonstrations.

    ``wrong`` (N, F) booleans (or any per-sequence values, e.g. the difference of two
    methods' errors on the same sequences, for a paired interval), ``groups`` (N,) the
    demonstration of each sequence (its noise draws are not independent of each other, so a
    demonstration is resampled with all of its draws). Returns (F, 2): lower and upper bound of
    the mean over sequences.
    """
    ids, g = np.unique(groups, return_inverse=True)
    sums = np.zeros((len(ids), wrong.shape[1]))
    np.add.at(sums, g, wrong.astype(float))
    counts = np.bincount(g, minlength=len(ids)).astype(float)
    w = np.random.default_rng(seed).multinomial(len(ids), np.full(len(ids), 1.0 / len(ids)),
                                                size=n_boot).astype(float)
    err = (w @ sums) / (w @ counts)[:, None]  # (B, F)
    return np.percentile(err, [2.5, 97.5], axis=0).T


def length_records(method, split, cond, res, y, fractions, tl, n_letters,
                   groups: np.ndarray | None = None, seed: int = 0) -> list[dict]:
    """One record per fraction; ``groups`` (the demonstration of each sequence) adds
    ``recognition_error_ci_lo`` and ``_ci_hi``, a 95 % bootstrap interval over
    demonstrations."""
    out = []
    ci = None
    if groups is not None:
        pred = np.asarray(res["pred"])
        ci = bootstrap_ci(pred != np.asarray(y)[:, None], groups, seed)
    for i, (f, t) in enumerate(zip(fractions, tl, strict=True)):
        n = len(y)
        if t == 0:
            rec_err, top3 = 1.0 - 1.0 / n_letters, 1.0 - min(3, n_letters) / n_letters
            correct = np.zeros(n, bool)
        else:
            correct = res["pred"][:, i] == y
            rec_err = float(1.0 - correct.mean())
            top3 = float((res["rank"][:, i] >= 3).mean())
        s = res["synth"][:, i] if res["synth"] is not None else None
        defined = s is not None and 0 < t < len(res["top"][0])
        out.append({
            "method": method, "split": split, "condition": cond, "fraction": float(f),
            "prefix_samples": int(t), "n_sequences": int(n),
            "recognition_error": float(rec_err), "top3_error": float(top3),
            "synthesis_error": _mean_or_none(s) if defined else None,
            "synthesis_error_correct": _mean_or_none(s[correct]) if defined else None,
            "synthesis_error_wrong": _mean_or_none(s[~correct]) if defined else None,
            "n_correct": int(correct.sum()), "n_wrong": int(n - correct.sum()),
        })
        if ci is not None:
            lo, hi = (rec_err, rec_err) if t == 0 else ci[i]
            out[-1]["recognition_error_ci_lo"] = float(lo)
            out[-1]["recognition_error_ci_hi"] = float(hi)
    return out


# --------------------------------------------------------------------------------------------
# Runner
# --------------------------------------------------------------------------------------------
def _timed_task(fn, *args) -> Chunk:
    """Run a task and record its CPU time in ``extra["cpu_s"]``."""
    t0 = time.process_time()
    out = fn(*args)
    if isinstance(out, Chunk):
        out.extra["cpu_s"] = time.process_time() - t0
    return out


def _chunks(n: int, size: int):
    return [(lo, min(n, lo + size)) for lo in range(0, n, size)]


class _Inline:
    """Executor stand-in that runs tasks at submit time (``--jobs 1``)."""

    class _Done:
        def __init__(self, v):
            self._v = v

        def result(self):
            return self._v

    def submit(self, fn, *a):
        return self._Done(fn(*a))

    def shutdown(self, wait=True):
        pass


def run(train: Dataset, tests: dict[str, Dataset], quick: bool, seed: int, jobs: int,
        synth_draws: int = 1, log=print) -> dict:
    from ..cloud.train import TrainConfig, train_bank

    timings = {}
    t0 = time.perf_counter()
    cfg = TrainConfig()
    bank = train_bank(train, cfg)
    timings["train_bank_s"] = time.perf_counter() - t0
    # the recognizer's confidence, calibrated on the training demonstrations alone (2-fold
    # cross-validation), once for each sensor the Remote may have
    from ..recognition.calibrate import calibrate_sensors
    t0 = time.perf_counter()
    sensor = paper_sensor(bank.kinds, bank.n_dims)
    calibrations = calibrate_sensors(train, cfg, sensor, jobs, seed)
    temperatures = {k: c["temperature"] for k, c in calibrations.items()}
    dofs = {k: c["dof"] for k, c in calibrations.items()}
    duration_scales = {k: c["duration_scale"] for k, c in calibrations.items()}
    timings["calibrate_s"] = time.perf_counter() - t0
    log(f"recognizer calibration (2-fold CV on the training demonstrations): temperature "
        f"clean {temperatures['clean']:.3g}, noisy {temperatures['noisy']:.3g}; emission dof "
        f"(None: Gaussian) clean {dofs['clean']}, noisy {dofs['noisy']}; duration spreads "
        f"x{duration_scales['clean']:g} clean, x{duration_scales['noisy']:g} noisy")
    labels = list(bank.labels)
    L = len(labels)
    seqs = np.random.SeedSequence(seed).spawn(len(SPLITS))
    ts = {s: make_test_set(s, tests[s], labels, bank.kinds, np.random.default_rng(seqs[i]))
          for i, s in enumerate(SPLITS)}
    T = ts["heldout"].x_clean.shape[1]
    if ts["insample"].x_clean.shape[1] != T:
        raise DataError("training and test demonstrations have different numbers of samples")
    fractions = QUICK_FRACTIONS if quick else FRACTIONS
    tl = prefix_lengths(fractions, T)
    train_x = [features(train[Lb].pos, train.dt, bank.kinds) for Lb in labels]
    # DTW references: [pos, s * vel] of every training demonstration, strided
    stride = QUICK_DTW_STRIDE if quick else DTW_STRIDE
    allx = np.concatenate([x.reshape(-1, x.shape[-1]) for x in train_x])
    kinds = list(bank.kinds)
    d = bank.n_dims
    scale = np.ones(allx.shape[1])
    vel_scale = None
    if "pos" in kinds and "vel" in kinds:
        p = allx[:, kinds.index("pos") * d:(kinds.index("pos") + 1) * d]
        v = allx[:, kinds.index("vel") * d:(kinds.index("vel") + 1) * d]
        vel_scale = float(p.std() / v.std())
        scale[kinds.index("vel") * d:(kinds.index("vel") + 1) * d] = vel_scale
    refs = np.concatenate([x[:, ::stride] * scale for x in train_x])
    ref_y = np.concatenate([np.full(len(x), j) for j, x in enumerate(train_x)])
    _G.clear()
    _G.update(bank=bank, calibrations=calibrations, tests=ts, prefix_lengths=tl,
              train_x=train_x, dtw_stride=stride,
              dtw_scale=scale, dtw_refs=refs.astype(np.float32), dtw_ref_y=ref_y)
    try:
        import hmmlearn  # noqa: F401

        have_hmmlearn = True
    except ImportError:  # pragma: no cover - optional
        have_hmmlearn = False
        log("hmmlearn not installed: skipping the hmmlearn baselines")

    t1 = time.perf_counter()
    if jobs > 1:
        ex = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork"))
    else:
        ex = _Inline()
    futures: list = []
    try:
        fit_futs = []
        if have_hmmlearn:
            n_iter = 5 if quick else cfg.max_iter
            fit_futs = [ex.submit(_hmmlearn_fit_task, m, n_iter, cfg.tol, cfg.reg)
                        for m in range(L)]
        work = []
        for split in SPLITS:
            for cond in CONDITIONS:
                n = ts[split].n(cond)
                n_syn = len(ts[split].y) * (1 if cond == "clean" else synth_draws)
                work.append((n + n_syn, n, _teleseg_task, ("teleseg", split, cond),
                             cond == "noisy", n_syn, TELESEG_CHUNK))
                if cond == "clean":
                    work.append((n, n, _teleseg_task,
                                 ("teleseg-noiseaware-on-clean", split, cond), True, 0,
                                 TELESEG_CHUNK))
                work.append((n, n, _dtw_task, ("dtw", split, cond), None, None, DTW_CHUNK))
        work.sort(key=lambda w: -w[0])  # the biggest first
        for _, n, fn, key, a, b, size in work:
            for lo, hi in _chunks(n, size):
                args = (key, lo, hi) if fn is _dtw_task else (key, lo, hi, a, b)
                futures.append(ex.submit(_timed_task, fn, *args))
        # the tempo study: the calibrated durations and the fitted ones, if they differ
        # and the calibrated ones with the Remote's tempo adaptation
        scales = sorted({duration_scales["clean"], 1.0})
        tempo_futs = [ex.submit(_tempo_task, tempo, k, k == duration_scales["clean"], seed)
                      for tempo in (QUICK_TEMPOS if quick else TEMPOS) for k in scales]
        hml_params = [f.result() for f in fit_futs]
        timings["hmmlearn_fit_done_s"] = time.perf_counter() - t1
        if have_hmmlearn:
            for split in SPLITS:
                for cond in CONDITIONS:
                    variants = [("hmmlearn", False)] + ([("hmmlearn-noiseaware", True)]
                                                        if cond == "noisy" else [])
                    for name, na in variants:
                        for lo, hi in _chunks(ts[split].n(cond), HMMLEARN_CHUNK):
                            futures.append(ex.submit(_timed_task, _hmmlearn_task,
                                                     (name, split, cond), lo, hi, hml_params,
                                                     na))
        chunks = [f.result() for f in futures]
        tempo_out = [f.result() for f in tempo_futs]
        dtw_diff = dtw_check()
    finally:
        ex.shutdown(wait=True)
    timings["evaluate_s"] = time.perf_counter() - t1

    by_key: dict[tuple, list[Chunk]] = {}
    for c in chunks:
        by_key.setdefault(c.key, []).append(c)
    records, commits, raw = [], [], {}
    score_check = []
    synth_s = 0.0
    synth_fail = 0
    cpu: dict[str, float] = {}
    for method in METHODS:
        for split in SPLITS:
            for cond in CONDITIONS:
                key = (method, split, cond)
                if key not in by_key:
                    continue
                cs = by_key[key]
                for c in cs:
                    if "score_check" in c.extra:
                        score_check.append(c.extra["score_check"])
                    synth_s += c.extra.get("synth_s", 0.0)
                    cpu[method] = cpu.get(method, 0.0) + c.extra.get("cpu_s", 0.0)
                    synth_fail += c.extra.get("synth_failures", 0)
                res = _merge(cs)
                y = ts[split].labels(cond)
                raw[key] = (res, y)
                records += length_records(method, split, cond, res, y, fractions, tl, L,
                                          groups=ts[split].demos(cond), seed=seed)
                commits += commit_records(method, split, cond, res["top"], res["ptop"], y)
    cpu["teleseg-tempo"] = sum(o["cpu_s"] for o in tempo_out)
    tempo_records = [r for o in tempo_out for r in o["records"]]
    tempo_commits = [r for o in tempo_out for r in o["commits"]]
    timings["total_s"] = time.perf_counter() - t0
    meta = {
        "dataset": train.name, "labels": labels, "n_letters": L, "n_samples": int(T),
        "dt": float(train.dt), "n_train_demos": {Lb: train[Lb].n_demos for Lb in labels},
        "n_test_demos": {s: int(len(ts[s].y)) for s in SPLITS},
        "n_draws": N_DRAWS, "noise_half_width": NOISE_HALF_WIDTH, "seed": seed,
        "quick": quick, "fractions": list(fractions), "prefix_samples": [int(t) for t in tl],
        "n_states": bank.n_states, "max_duration": int(bank.hsmm.duration_pmf.shape[-1]),
        "temperatures": temperatures,
        "dofs": dofs, "duration_scales": duration_scales,
        "kinds": list(bank.kinds), "dtw_stride": stride, "dtw_vel_scale": vel_scale,
        "dtw_step_pattern": "asymmetric", "hmmlearn_n_iter": 5 if quick else cfg.max_iter,
        "jobs": jobs, "timings": timings, "cpu_s_by_method": cpu, "synthesis_cpu_s": synth_s,
        "synthesis_failures": synth_fail, "synthesis_noisy_draws": synth_draws,
        "checks": {"hmmlearn_prefix_vs_score_max_abs": max(score_check) if score_check
                   else None, "dtw_vs_dtw_python_max_abs": dtw_diff},
        "hmmlearn_em_iters": [p[4] for p in hml_params],
    }
    groups = {(s, c): ts[s].demos(c) for s in SPLITS for c in CONDITIONS}
    return {"schema": SCHEMA, "meta": meta, "records": records, "commit": commits,
            "tempo": tempo_records, "tempo_commit": tempo_commits, "_raw": raw,
            "_groups": groups}


# --------------------------------------------------------------------------------------------
# Targets and report
# --------------------------------------------------------------------------------------------
def _rec(records, method, split, cond, f):
    for r in records:
        if (r["method"], r["split"], r["condition"]) == (method, split, cond) and \
                abs(r["fraction"] - f) < 1e-9:
            return r
    return None


def _series(records, method, split, cond):
    return sorted((r for r in records if (r["method"], r["split"], r["condition"])
                   == (method, split, cond)), key=lambda r: r["fraction"])


def _paired_interval(res: dict, cond: str, f: float):
    """95 % bootstrap interval (over test demonstrations) of teleseg's held-out error minus the
    better baseline's at fraction ``f``, on the same sequences; None without the raw results."""
    raw, groups = res.get("_raw"), res.get("_groups")
    if not raw or not groups:
        return None
    i = int(np.argmin(np.abs(np.asarray(res["meta"]["fractions"]) - f)))
    ours = raw.get(("teleseg", "heldout", cond))
    if ours is None:
        return None
    r0, y = ours
    best, err = None, np.inf
    for m in ("hmmlearn", "dtw"):
        if (m, "heldout", cond) in raw:
            rb_, yb = raw[(m, "heldout", cond)]
            e = float((rb_["pred"][:, i] != yb).mean())
            if e < err:
                best, err = rb_, e
    if best is None:
        return None
    diff = (r0["pred"][:, i] != y).astype(float) - (best["pred"][:, i] != y).astype(float)
    lo, hi = bootstrap_ci(diff[:, None], groups[("heldout", cond)], res["meta"]["seed"])[0]
    return float(lo), float(hi)


def evaluate_targets(res: dict) -> list[dict]:
    recs = res["records"]
    out = []
    for cond in CONDITIONS:
        ours = {r["fraction"]: r["recognition_error"] for r in
                _series(recs, "teleseg", "heldout", cond) if r["fraction"] >= 0.2 - 1e-9}
        base = {}
        for m in ("hmmlearn", "dtw"):
            for r in _series(recs, m, "heldout", cond):
                if r["fraction"] in ours:
                    base[r["fraction"]] = min(base.get(r["fraction"], np.inf),
                                              r["recognition_error"])
        if not base:
            continue
        worst = max(ours, key=lambda f: ours[f] - base.get(f, np.inf))
        margin = ours[worst] - base[worst]
        bad = [f for f in ours if ours[f] > base[f] + 1e-12]
        paired = _paired_interval(res, cond, worst) if margin > 0 else None
        out.append({"name": f"teleseg <= best baseline, heldout {cond}, every length >= 20%",
                    "passed": not bad, "value": margin, "limit": 0.0,
                    "detail": (f"worst margin {margin:+.4f} at {worst:.0%} (teleseg "
                               f"{ours[worst]:.4f} vs {base[worst]:.4f})"
                               + (f"; worse at {', '.join(f'{f:.0%}' for f in sorted(bad))}"
                                  if bad else "")
                               + (f"; paired 95 % bootstrap interval of the difference at "
                                  f"{worst:.0%}: {paired[0]:+.3f} to {paired[1]:+.3f}"
                                  if paired is not None else ""))})
    for f, lim in TARGET_NOISY.items():
        r = _rec(recs, "teleseg", "heldout", "noisy", f)
        if r is None:
            continue
        v = r["recognition_error"]
        ci = (r["recognition_error_ci_lo"], r["recognition_error_ci_hi"]) \
            if "recognition_error_ci_lo" in r else None
        out.append({"name": f"teleseg heldout noisy recognition error at {f:.0%}",
                    "passed": v <= lim, "value": v, "limit": lim,
                    "detail": f"{v:.4f} <= {lim}" + (
                        f" (95 % bootstrap interval over demonstrations {ci[0]:.3f}-{ci[1]:.3f})"
                        if ci else "")})
    crs = [c for c in res["commit"] if (c["method"], c["split"], c["condition"])
           == ("teleseg", "heldout", "noisy")]
    if crs:
        b = best_rule(crs)
        if b is None:
            low = min((c for c in crs if c["wrong_among_commits"] is not None),
                      key=lambda c: c["wrong_among_commits"], default=None)
            lowest = "" if low is None else (
                f" (lowest: {low['wrong_among_commits']:.2%} with {_rule_name(low)}, median "
                f"commit at {low['median_commit_pct']:.1f}%)")
            out.append({"name": "commit rule: <=1% wrong, median commit <= 45% (heldout noisy)",
                        "passed": False, "value": None, "limit": TARGET_MEDIAN_COMMIT_PCT,
                        "detail": "no rule has <= 1% wrong commits among commits" + lowest})
        else:
            v = b["median_commit_pct"]
            out.append({"name": "commit rule: <=1% wrong, median commit <= 45% (heldout noisy)",
                        "passed": v <= TARGET_MEDIAN_COMMIT_PCT, "value": v,
                        "limit": TARGET_MEDIAN_COMMIT_PCT,
                        "detail": f"best rule {_rule_name(b)}: wrong {b['wrong_among_commits']:.2%}"
                                  f" of commits, no commit {b['no_commit_share']:.2%}, median "
                                  f"commit at {v:.1f}%"})
    for f, lim in TARGET_SYNTH.items():
        r = _rec(recs, "teleseg", "heldout", "clean", f)
        if r is None or r["synthesis_error_correct"] is None:
            continue
        v = r["synthesis_error_correct"]
        out.append({"name": f"synthesis error, correct letter, heldout clean, at {f:.0%}",
                    "passed": v <= lim, "value": v, "limit": lim,
                    "detail": f"{v:.3f} cm <= {lim} cm"})
    return out


def _rule_name(c: dict) -> str:
    if c["rule"] == "window":
        return f"window W={c['window']}"
    return f"posterior >= {c['threshold']:g}, W={c['window']}"


def _fmt(v, spec=".3f", none="-"):
    return none if v is None else format(v, spec)


def _first_below(series, thr):
    for r in series:
        if r["recognition_error"] < thr:
            return f"{r['fraction']:.0%}"
    return "never"


def tempo_lines(res: dict) -> list[str]:
    """The tempo study's tables: recognition error, then the calibrated commit rule, against
    replay speed, one row per duration scale and tempo model."""
    recs = res.get("tempo") or []
    if not recs:
        return []
    tempos = sorted({r["tempo"] for r in recs})
    rows = sorted({(r["duration_scale"], r["tempo_model"]) for r in recs},
                  key=lambda km: (-km[0], km[1] != "fixed"))

    def table(title: str, cell) -> list[str]:
        out = ["", title, "",
               "| duration spreads | " + " | ".join(f"tempo x{t:g}" for t in tempos) + " |",
               "|---|" + "---:|" * len(tempos)]
        for k, model in rows:
            tag = ("fitted" if k == 1.0 else "calibrated") + (
                ", tempo from the letters before" if model == "adapted" else "")
            out.append(f"| x{k:g} ({tag}) | " + " | ".join(cell(t, k, model) for t in tempos)
                       + " |")
        return out

    def same(r, t, k, model):
        return (r["tempo"], r["duration_scale"], r["tempo_model"]) == (t, k, model)

    at = " / ".join(f"{f:.0%}" for f in sorted({r["fraction"] for r in recs}))
    lines = table("Tempo study (teleseg, held-out clean demonstrations replayed faster or "
                  f"slower; recognition error at {at} of the letter):",
                  lambda t, k, m: " / ".join(f"{r['recognition_error']:.3f}" for r in recs
                                             if same(r, t, k, m)))
    commits = res.get("tempo_commit") or []
    if commits:
        c0 = commits[0]

        def commit_cell(t, k, m):
            c = next((c for c in commits if same(c, t, k, m)), None)
            return "-" if c is None else (f"{c['wrong_commit_share']:.1%} / "
                                          f"{_fmt(c['median_commit_pct'], '.0f')}% / "
                                          f"{c['no_commit_share']:.1%}")

        lines += table(f"The calibrated commit rule at each speed (posterior >= "
                       f"{c0['threshold']:g} for {c0['window']} samples): wrong commits / "
                       "median commit point / no commit:", commit_cell)
    return lines


def report_lines(res: dict) -> list[str]:
    meta, recs = res["meta"], res["records"]
    fr = meta["fractions"]
    tf = [f for f in TABLE_FRACTIONS if f in fr]
    sf = [f for f in SYNTH_TABLE_FRACTIONS if f in fr]
    lines = [
        f"data: {meta['dataset']}: {meta['n_letters']} letters, {meta['n_samples']} samples, "
        f"dt {meta['dt']:g} s; test demos heldout {meta['n_test_demos']['heldout']}, insample "
        f"{meta['n_test_demos']['insample']}; noisy = {meta['n_draws']} draws of U(-2,2) cm pos, "
        f"U(-20,20) cm/s vel; seed {meta['seed']}",
        f"models: teleseg HSMM K={meta['n_states']} Dmax={meta['max_duration']}; hmmlearn "
        f"GaussianHMM K={meta['n_states']} full, left-to-right, n_iter={meta['hmmlearn_n_iter']}; "
        f"dtw 1-NN open-end asymmetric, stride {meta['dtw_stride']}, vel scale "
        f"{_fmt(meta['dtw_vel_scale'], '.4f')}",
        "",
        "| method | split | condition | n | " + " | ".join(f"err@{f:.0%}" for f in tf)
        + " | first <10% | first <1% | " + " | ".join(f"synth@{f:.0%} correct (cm)" for f in sf)
        + " |",
        "|---|---|---|---:|" + "---:|" * (len(tf) + 2 + len(sf)),
    ]
    for m in METHODS:
        for s in SPLITS:
            for c in CONDITIONS:
                ser = _series(recs, m, s, c)
                if not ser:
                    continue
                row = [m, s, c, str(ser[0]["n_sequences"])]
                row += [_fmt(_rec(recs, m, s, c, f)["recognition_error"]) for f in tf]
                row += [_first_below(ser, 0.10), _first_below(ser, 0.01)]
                row += [_fmt(_rec(recs, m, s, c, f)["synthesis_error_correct"]) for f in sf]
                lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Commit rules (wrong = share of sequences with a wrong commit; median commit "
              "point over the sequences that committed):", "",
              "| method | split | condition | rule | wrong | wrong/commits | no commit | "
              "median commit | mean commit |", "|---|---|---|---|---:|---:|---:|---:|---:|"]

    def crow(c, tag=""):
        return (f"| {c['method']} | {c['split']} | {c['condition']} | {_rule_name(c)}{tag} | "
                f"{c['wrong_commit_share']:.2%} | {_fmt(c['wrong_among_commits'], '.2%')} | "
                f"{c['no_commit_share']:.2%} | {_fmt(c['median_commit_pct'], '.1f')}% | "
                f"{_fmt(c['mean_commit_pct'], '.1f')}% |")

    for m in METHODS:
        for s in SPLITS:
            for c in CONDITIONS:
                crs = [r for r in res["commit"] if (r["method"], r["split"], r["condition"])
                       == (m, s, c)]
                if not crs:
                    continue
                paper = [r for r in crs if r["rule"] == "window" and r["window"] == 40]
                for r in paper:
                    lines.append(crow(r, " (paper)"))
                b = best_rule(crs)
                if b is not None and b not in paper:
                    lines.append(crow(b, " (best)"))
    lines += ["", "All rules, teleseg heldout noisy:", "",
              "| rule | wrong | wrong/commits | no commit | median commit | mean commit |",
              "|---|---:|---:|---:|---:|---:|"]
    for r in res["commit"]:
        if (r["method"], r["split"], r["condition"]) == ("teleseg", "heldout", "noisy"):
            lines.append("| " + crow(r).split(" | ", 3)[3])
    lines += tempo_lines(res)
    ch = meta["checks"]
    lines += ["", f"checks: hmmlearn forward lattice vs score max |diff| "
              f"{_fmt(ch['hmmlearn_prefix_vs_score_max_abs'], '.2e')} nats; DTW vs dtw-python "
              f"max rel diff {_fmt(ch['dtw_vs_dtw_python_max_abs'], '.2e')}; synthesis failures "
              f"{meta['synthesis_failures']}",
              f"time: train bank {meta['timings']['train_bank_s']:.1f} s, evaluate "
              f"{meta['timings']['evaluate_s']:.1f} s ({meta['jobs']} processes; CPU s: "
              + ", ".join(f"{k} {v:.1f}" for k, v in meta["cpu_s_by_method"].items())
              + f", of which synthesis {meta['synthesis_cpu_s']:.1f}), total "
              f"{meta['timings']['total_s']:.1f} s",
              ""]
    for t in res["targets"]:
        lines.append(f"{'PASS' if t['passed'] else 'FAIL'}: {t['name']}: {t['detail']}")
    return lines


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------
def write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not rows:
        path.write_text("")
        return
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if v is None else v for k, v in r.items()})


def commit_csv_path(path: Path) -> Path:
    return path.with_name(path.stem + "_commit" + (path.suffix or ".csv"))


def public(res: dict) -> dict:
    return {k: v for k, v in res.items() if not k.startswith("_")}


def write_figures(res: dict, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    recs, raw = res["records"], res["_raw"]
    fr = np.array(res["meta"]["fractions"])
    paths = []
    styles = {"teleseg": "C3", "teleseg-noiseaware-on-clean": "C1", "hmmlearn": "C0",
              "hmmlearn-noiseaware": "C9", "dtw": "C2"}
    for split in SPLITS:
        fig, ax = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
        for m in METHODS:
            for c in CONDITIONS:
                ser = _series(recs, m, split, c)
                if not ser:
                    continue
                ax[0].plot(100 * fr, [r["recognition_error"] for r in ser], color=styles[m],
                           ls="-" if c == "noisy" else "--", marker=".",
                           label=f"{m} ({c})")
        for c in CONDITIONS:
            ser = _series(recs, "teleseg", split, c)
            ls = "-" if c == "noisy" else "--"
            for k, col, lab in (("synthesis_error", "k", "all"),
                                ("synthesis_error_correct", "C2", "correct"),
                                ("synthesis_error_wrong", "C3", "wrong")):
                v = [np.nan if r[k] is None else r[k] for r in ser]
                ax[1].plot(100 * fr, v, color=col, ls=ls, marker=".",
                           label=f"teleseg {lab} ({c})")
        for a in ax:
            a.axvline(30, color="r", lw=0.8)
            a.grid(alpha=0.3)
        ax[0].set_ylabel("recognition error (eq. 17)")
        ax[0].set_title(f"Fig. 7 II, {split}: recognition and synthesis error vs length")
        ax[0].legend(fontsize=7, ncol=2)
        ax[1].set_ylabel("synthesis error (cm / sample, eq. 18)")
        ax[1].set_xlabel("length of the partial trajectory (%)")
        ax[1].legend(fontsize=7, ncol=2)
        fig.tight_layout()
        p = out / f"fig7_II_{split}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

        fig, ax = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for a, c in zip(ax, CONDITIONS, strict=True):
            key = ("teleseg", split, c)
            if key not in raw:
                continue
            r, y = raw[key]
            idx = [i for i in range(len(fr)) if 0 < fr[i] < 1]
            pos = 100 * fr[idx]
            good, bad = [], []
            for i in idx:
                ok = r["pred"][:, i] == y
                s = r["synth"][:, i]
                good.append(s[ok & np.isfinite(s)])
                bad.append(s[~ok & np.isfinite(s)])
            w = 1.6 if len(idx) > 8 else 3.0
            for data, off, col, lab in ((good, -w / 2, "C2", "correct"),
                                        (bad, w / 2, "C3", "wrong")):
                keep = [j for j, d in enumerate(data) if d.size]
                if not keep:
                    continue
                bp = a.boxplot([data[j] for j in keep], positions=pos[keep] + off, widths=w,
                               patch_artist=True, showfliers=False, manage_ticks=False)
                for b in bp["boxes"]:
                    b.set_facecolor(col)
                    b.set_alpha(0.5)
                a.plot([], [], color=col, lw=6, alpha=0.5, label=lab)
            a.set_title(f"Fig. 7 III, {split} {c}: synthesis error, correct vs wrong")
            a.set_xlabel("length of the partial trajectory (%)")
            a.grid(alpha=0.3)
            a.legend()
        ax[0].set_ylabel("synthesis error (cm / sample)")
        fig.tight_layout()
        p = out / f"fig7_III_{split}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------
def parse_args(argv):
    from ..cli import checks

    p = checks.Parser(prog="teleseg bench recognition", description=__doc__.split("\n")[0])
    p.add_argument("--data", type=checks.existing_dir, default=None,
                   help="2Dletters folder or CSV folder (default $TELESEG_DATA, else "
                        "../shared/data/2Dletters, else the fetch cache); split 8 / rest")
    p.add_argument("--train", type=checks.existing_dir, default=None,
                   help="CSV folder of training demonstrations")
    p.add_argument("--test", type=checks.existing_dir, default=None,
                   help="CSV folder of held-out test demonstrations")
    p.add_argument("--json", type=checks.writable_path, default=None,
                   help="write the JSON record here")
    p.add_argument("--csv", type=checks.writable_path, default=None,
                   help="write the length records here (commit records beside, *_commit.csv)")
    p.add_argument("--out", type=Path, default=None, help="figures, markdown, CSV and JSON")
    p.add_argument("--quick", action="store_true",
                   help="5 letters, 7 lengths, small baselines (< 20 s); never fails on targets")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise draws (0)")
    p.add_argument("--jobs", type=checks.positive_int, default=None,
                   help="worker processes (default min(2, CPUs))")
    p.add_argument("--synth-draws", type=int, default=SYNTH_DRAWS, choices=range(N_DRAWS + 1),
                   metavar=f"0..{N_DRAWS}",
                   help=f"noise draws per demo with synthesis in the noisy condition "
                        f"({SYNTH_DRAWS}; recognition always uses all {N_DRAWS})")
    a = p.parse_args(argv)
    if (a.train is None) != (a.test is None):
        p.error("--train and --test go together")
    if a.train is not None and a.data is not None:
        p.error("give either --data or --train/--test")
    if a.jobs is not None and a.jobs < 1:
        p.error("--jobs must be >= 1")
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    start = time.perf_counter()
    jobs = a.jobs or max(1, min(2, os.cpu_count() or 1))
    try:
        train, tests, source = load_data(a)
    except (DataError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        import threadpoolctl

        limits = threadpoolctl.threadpool_limits(limits=1)
    except ImportError:  # pragma: no cover - optional
        limits = contextlib.nullcontext()
    with limits:
        try:
            res = run(train, tests, a.quick, a.seed, jobs, a.synth_draws)
        except DataError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    res["meta"]["source"] = source
    res["targets"] = evaluate_targets(res)
    res["meta"]["wall_s"] = time.perf_counter() - start
    lines = report_lines(res)
    lines.append(f"wall time: {res['meta']['wall_s']:.1f} s")
    print("\n".join(lines))
    pub = public(res)
    jsons = [a.json] + ([a.out / "recognition_bench.json"] if a.out else [])
    for path in jsons:
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(pub, indent=1) + "\n")
    csvs = [a.csv] + ([a.out / "recognition_bench.csv"] if a.out else [])
    for path in csvs:
        if path is not None:
            write_csv(path, res["records"])
            write_csv(commit_csv_path(path), res["commit"])
    if a.out:
        (a.out / "recognition_bench.md").write_text("\n".join(lines) + "\n")
        for p in write_figures(res, a.out):
            print(f"wrote {p}")
    if a.quick:
        return 0
    return 0 if all(t["passed"] for t in res["targets"]) else 1


if __name__ == "__main__":
    sys.exit(main())
