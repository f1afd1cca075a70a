"""``teleseg bench writers``: recognition for operators the bank has never seen.

Usage::

    teleseg bench writers [--train DIR --test DIR] [--quick] [--seed N] [--json PATH]
                          [--out DIR]

Data
----
* Default: the simulated writers of :mod:`teleseg.data.writers`. The bank trains on writers
  ``0 .. W-1`` (:data:`TRAIN_WRITERS`), :data:`TRAIN_REPS` repetitions of every letter each;
  the *in-bank* test set is :data:`INBANK_REPS` further repetitions by the same writers; the
  *unseen* writers are ``100 .. 100 + U - 1`` (:data:`TEST_WRITERS`), :data:`TEST_REPS`
  repetitions of every letter each.
* ``--train DIR --test DIR``: two CSV folders (:mod:`teleseg.data.folder`) whose file names
  say the writer (``<writer>_<anything>.csv``, :func:`teleseg.data.writers.writer_of`). The last
  repetition of every letter by every training writer who drew it twice or more is the in-bank
  test set, the rest trains the bank.
* Per unseen writer and letter, the last :data:`EVAL_REPS` repetitions are evaluated; the ones
  before are the writer's *pool*: their recorded letters (the first ``k``) and the letters they
  drew before (a seeded order of the pool).

The bank is :func:`teleseg.cloud.train.train_bank` with the default configuration, calibrated
on the training demonstrations alone (:func:`teleseg.recognition.calibrate.
calibrate_temperature`, Student-t tails with 3 degrees of freedom, duration scales
:data:`DURATION_SCALES`, sharper while the sharpest wins); the novelty gate's thresholds
come from the training demonstrations too (:func:`teleseg.recognition.novelty.
calibrate_novelty`). Nothing is tuned on test writers: the gate's quantile and margin and
the adaptation's prior were chosen on a development set (seed 7), the study runs seed 0.

Studies (records ``study`` = ...)
---------------------------------
``writers``
    ``model`` = ``absolute`` (the bank as trained: no adaptation), ``relative`` (positions
    relative to the letter's start, :func:`teleseg.recognition.adapt.relative_bank`) with the
    shared affine map of :class:`~teleseg.recognition.adapt.SpaceTracker` estimated from the
    writer's ``adapted_after`` = 0, 1, 3, 10 letters before (recognized at pen-up, as the
    Remote does), and ``map`` (the relative bank MAP-adapted from ``recorded_per_letter`` = k
    = 1, 2, 3, 5 recorded letters per letter, :func:`~teleseg.recognition.adapt.map_adapt`).
    ``split`` ``unseen`` or ``inbank`` (writers the bank was trained on).
``placement``
    the in-bank test letters shifted by U(-3, 3) cm per axis and scaled about their centre by
    a factor log-uniform in [0.75, 1.33], per letter, seeded (``placed`` true) and as drawn
    (``placed`` false); models ``absolute``, ``relative`` and ``scaled`` (relative, every
    letter at every scale of :data:`teleseg.recognition.adapt.SCALES`, marginalized: size
    invariance within the letter; its gate calibrated the same way on the training letters).
``outofbank``
    the bank trained on 20 letters (the other 6, :data:`OUT_LETTERS`, left out; quick: one of
    five), tested with the unseen writers' letters in the bank (``split`` ``inbank``), those
    left out (``outofbank``), scribbles and pauses (:func:`scribbles`, :func:`pauses`). The
    open-set trade-off: commit records with ``min_progress`` (the calibrated rule with the
    gate waits until the top letter is that far through, :func:`teleseg.recognition.novelty.
    progress_mask`) for every value of ``PROGRESS_GRID``, on every test split, and on the
    training letters held out by leave-letters-out cross-validation (``split`` =
    ``cv-heldout``, :func:`leave_letters_out`: 4 seeded groups of the 20 letters, each
    recognized by a bank trained without it); ``meta["min_progress"]`` is the value the
    cross-validation chose (<= 1 % commits on the held-out training letters).

``--studies writers,placement,outofbank`` runs a part (each trains its own bank; targets of
the studies not run are not checked).

Records: ``study``, ``split``, ``model``, ``adapted_after``, ``recorded_per_letter``,
``placed``, ``gate`` (false: the calibrated commit rule alone; true: with the novelty gate),
``fraction``/``recognition_error`` (length records, :data:`FRACTIONS`; the novelty gate does
not change the top letter) and the commit records (``kind`` = ``commit``):
``wrong_commit_share`` (of all letters; for motions not in the bank every commit is wrong),
``no_commit_share``, ``median_commit_pct``, ``n_sequences``.

Targets (PASS/FAIL, each written once with its source: ``T_*`` below; a full run exits 1
when one fails): on unseen writers after 3 letters (relative, affine) full-letter error <=
0.05; the calibrated rule with the gate commits on >= 80 % of their letters with <= 1 % wrong;
with 3 recorded letters per letter, error at 30 % within 0.02 of the in-bank writers'
(absolute bank); placement: error at 30 / 50 % no more than 0.02 above the unplaced letters,
no more wrong commits. Out of bank (:data:`OUT_OF_BANK`, one target of four parts, all on the
same bank, rule and wait): <= 1 % wrong commits on the left-out letters *and* the in-bank
letters keep committing (>= 80 % committed, <= 1 % wrong, median commit before the end): a
wait that swallows the whole letter commits nothing wrongly and hides nothing, and fails. It
is checked with the gate alone and with the wait chosen by the cross-validation; beside the
latter, :func:`open_set_bound` reads the best the curve allows off the test letters (a
measured bound, never a choice).
"""

# ruff: noqa: E402
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..data.dataset import DataError, Dataset, Demos
from ..data.features import features
from .targets import Target

SCHEMA = "teleseg.writers_bench/1"
LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
TRAIN_WRITERS, TRAIN_REPS, INBANK_REPS = 8, 3, 2
TEST_WRITERS, TEST_REPS, EVAL_REPS = 6, 7, 2
QUICK = {"letters": "ABCDE", "train_writers": 3, "train_reps": 2, "inbank_reps": 1,
         "test_writers": 2, "test_reps": 3, "eval_reps": 1}
ADAPTED_AFTER = (0, 1, 3, 10)
RECORDED = (1, 2, 3, 5)
FRACTIONS = (0.3, 0.5, 1.0)
DURATION_SCALES = (1.0, 0.5, 0.25)
N_OUT = 6
STUDIES = ("writers", "placement", "outofbank")
CV_FOLDS = 4
PLACE_SHIFT_CM = 3.0
PLACE_SCALE = (0.75, 1.33)
N_NOISE_MOTIONS = 40

# ----------------------------------------------------------------------------- targets
# every target once, with its source (teleseg.bench.targets.Target)
_S4 = "goal, issue 13 §4"
T_FULL_ERROR = Target("recognition_error", "<=", 0.05, "unseen writers, adapted after 3 "
                      "letters: full-letter error <= 0.05", _S4)
T_COMMITTED = Target("commit_share", ">=", 0.80, "unseen writers, adapted after 3, gate: "
                     "letters committed >= 80 %", _S4)
T_WRONG = Target("wrong_commit_share", "<=", 0.01, "unseen writers, adapted after 3, gate: "
                 "wrong commits <= 1 %", _S4)
T_RECORDED_GAP = Target("error_gap", "<=", 0.02, "3 recorded letters per letter: error at "
                        "30 % within 0.02 of the in-bank writers'", _S4)
T_PLACEMENT_GAP = Target("error_gap", "<=", 0.02, "placement: error no more than 0.02 above "
                         "the unplaced letters", _S4)
T_PLACEMENT_WRONG = Target("extra_wrong_commit_share", "<=", 0.0, "placement: no extra wrong "
                           "commits", _S4)
# letters outside the bank: the goal (§3) holds only together with its cost to the letters in
# the bank, which must keep committing as §4 asks, and before the end of the letter (a rule
# that waits for the pen-up commits to nothing wrongly, and hides nothing)
T_OUT_WRONG = Target("wrong_commit_share", "<=", 0.01, "out of bank: wrong commits <= 1 %",
                     "goal, issue 13 §3")
T_IN_COMMITTED = Target("commit_share", ">=", 0.80, "in bank: letters committed >= 80 %", _S4)
T_IN_WRONG = Target("wrong_commit_share", "<=", 0.01, "in bank: wrong commits <= 1 %", _S4)
T_IN_BEFORE_END = Target("median_commit_pct", "<=", 95.0, "in bank: median commit before the "
                         "end (<= 95 % of the letter)",
                         "lead, issue 13 follow-up: a commit at the pen-up hides nothing")
OUT_OF_BANK = (T_OUT_WRONG, T_IN_COMMITTED, T_IN_WRONG, T_IN_BEFORE_END)
"""The out-of-bank target: all four on the same bank, rule and wait."""
TARGET_WRONG = T_OUT_WRONG.bound


# ----------------------------------------------------------------------------- data
def _writer_sets(args, q: dict) -> tuple[Dataset, Dataset, Dataset, str]:
    """(training, in-bank test, unseen test) data sets."""
    from ..data.writers import generate_writers, writers_of

    if args.train is not None:
        from ..data.folder import load_folder

        full = load_folder(args.train)
        unseen = load_folder(args.test)
        missing = [L for L in unseen.labels if L not in full.labels]
        if missing:
            raise DataError(f"{args.test}: labels {''.join(missing)} are not in {args.train}")
        tr, ib = {}, {}
        for L in full.labels:
            d = full[L]
            w = writers_of(d)
            last = np.array([i == np.flatnonzero(w == w[i])[-1] and (w == w[i]).sum() >= 2
                             for i in range(d.n_demos)])
            if (~last).sum() < 4:
                raise DataError(f"{args.train}: label {L!r} needs at least 4 training "
                                f"demonstrations besides each writer's last")
            tr[L] = d.subset(np.flatnonzero(~last))
            if last.any():
                ib[L] = d.subset(np.flatnonzero(last))
        if not ib:
            raise DataError(f"{args.train}: no writer drew a letter twice; no in-bank test set")
        return (Dataset(full.name, tr), Dataset(full.name + "/inbank", ib), unseen,
                f"--train {args.train} --test {args.test}")
    letters = q["letters"]
    tw = range(q["train_writers"])
    train = generate_writers(tw, q["train_reps"], letters, seed=args.seed)
    inbank = generate_writers(tw, q["inbank_reps"], letters, seed=args.seed,
                              first_rep=q["train_reps"])
    unseen = generate_writers(range(100, 100 + q["test_writers"]), q["test_reps"], letters,
                              seed=args.seed)
    return train, inbank, unseen, f"simulated writers, seed {args.seed}"


class Seqs:
    """Test sequences: positions (n, T, 2), letter index (n,), writer (n,), repetition of
    that letter by that writer (n,)."""

    def __init__(self, ds: Dataset, labels: list[str]):
        from ..data.writers import writers_of

        pos, y, w, r = [], [], [], []
        for L in ds.labels:
            d = ds[L]
            ws = writers_of(d)
            pos.append(d.pos)
            y.append(np.full(d.n_demos, labels.index(L)))
            w.append(ws)
            r.append(np.array([(ws[:i] == ws[i]).sum() for i in range(d.n_demos)]))
        lens = {p.shape[1] for p in pos}
        if len(lens) != 1:
            raise DataError(f"{ds.name}: labels have different numbers of samples")
        self.pos, self.y = np.concatenate(pos), np.concatenate(y)
        self.writer, self.rep = np.concatenate(w), np.concatenate(r)
        self.dt = ds.dt

    def take(self, sel) -> Seqs:
        out = object.__new__(Seqs)
        out.pos, out.y, out.writer, out.rep = (self.pos[sel], self.y[sel], self.writer[sel],
                                               self.rep[sel])
        out.dt = self.dt
        return out

    def __len__(self):
        return len(self.y)


def scribbles(n: int, rng, T: int = 200) -> np.ndarray:
    """Smooth random motions (n, T, 2), cm: a sum of 3 sinusoids per axis of random
    frequency (0.3-2 cycles per motion), amplitude and phase, started and ended at rest
    (minimum-jerk time law)."""
    u = np.linspace(0, 1, T)
    s = u ** 3 * (10 - 15 * u + 6 * u ** 2)
    f = rng.uniform(0.3, 2.0, (n, 2, 3))
    a = rng.uniform(1.0, 5.0, (n, 2, 3))
    ph = rng.uniform(0, 2 * np.pi, (n, 2, 3))
    x = (a[..., None] * np.sin(2 * np.pi * f[..., None] * s + ph[..., None])).sum(2)
    return np.swapaxes(x, 1, 2) + rng.uniform(-4, 4, (n, 1, 2))


def pauses(n: int, rng, T: int = 200) -> np.ndarray:
    """The pen at rest where a letter could start (n, T, 2), with a slow 0.05 cm tremor."""
    p0 = rng.uniform(-6, 6, (n, 1, 2))
    k = np.cumsum(rng.normal(0, 0.005, (n, T, 2)), 1)
    return p0 + np.clip(k, -0.05, 0.05)


def place(pos: np.ndarray, rng) -> np.ndarray:
    """Each letter shifted by U(-3, 3) cm per axis and scaled about its centre by a
    log-uniform factor in [0.75, 1.33]."""
    n = len(pos)
    c = pos.mean(1, keepdims=True)
    s = np.exp(rng.uniform(*np.log(PLACE_SCALE), (n, 1, 1)))
    return c + s * (pos - c) + rng.uniform(-PLACE_SHIFT_CM, PLACE_SHIFT_CM, (n, 1, 2))


# ----------------------------------------------------------------------------- recognition
def recognize(bank, pos: np.ndarray, relative: bool, inverse=None, novelty=None,
              scales=None) -> dict:
    """Top letter and its tempered posterior after each sample, and the novelty gate
    (``scales``: every letter at every scale, marginalized; relative models only)."""
    from ..recognition.adapt import (
        map_features,
        recognize_scale_invariant,
        scaled_params,
        to_relative,
    )
    from ..recognition.novelty import batch_filler, known_mask
    from ..recognition.online import recognize_batch

    p = to_relative(pos) if relative else pos
    x = features(p, bank.dt, bank.kinds)
    if inverse is not None:
        x = map_features(x, inverse)
    params = bank.recognition_hsmm()
    if scales is None:
        r = recognize_batch(params, x, temperature=bank.temperature, dof=bank.dof)
    else:
        r = recognize_scale_invariant(bank, x, scales)
        params = scaled_params(params, scales)
    top = r.log_likelihood.argmax(-1)
    out = {"top": top, "ptop": r.posterior.max(-1)}
    if novelty is not None:
        out["known"] = known_mask(r.log_likelihood, batch_filler(params, x, bank.dof), top,
                                  novelty)
    return out


def _commit(res: dict, gate: bool, allow=None):
    from ..recognition.commit import calibrated_rule
    from .recbench.commits import commit_points

    rule = calibrated_rule()
    ptop = res["ptop"] * res["known"] if gate else res["ptop"]
    if allow is not None:
        ptop = ptop * allow
    return commit_points(res["top"], ptop, rule.window, rule.threshold)


def progress_records(key: dict, res: dict, y, expected_lengths, grid) -> list[dict]:
    """Commit records (gate on) of the calibrated rule that also waits until the top letter
    is ``min_progress`` of the way through, for every value of ``grid``."""
    from ..recognition.novelty import progress_mask

    out = []
    n, T = res["top"].shape
    for p in grid:
        letter, when = _commit(res, True, progress_mask(res["top"], expected_lengths, p))
        done = when > 0
        wrong = done if y is None else done & (letter != y)
        out.append(dict(key, kind="commit", gate=True, min_progress=float(p), n_sequences=int(n),
                        wrong_commit_share=float(wrong.mean()),
                        no_commit_share=float((~done).mean()),
                        median_commit_pct=float(np.median(100.0 * when[done] / T))
                        if done.any() else None))
    return out


def leave_letters_out(train: Dataset, keep: list[str], bank, seed: int, grid, folds: int,
                      log=print) -> tuple[list[dict], float | None]:
    """Leave-letters-out cross-validation on the training data alone: the bank's letters
    ``keep`` in ``folds`` seeded groups; per group a bank without it (the same configuration
    and calibration) recognizes the group's training letters, every commit to them is wrong.
    Returns the records (``split`` = ``cv-heldout``) and the smallest ``min_progress`` of
    ``grid`` with at most :data:`TARGET_WRONG` wrong commits over all groups (None: none)."""
    from ..cloud.train import TrainConfig, train_bank

    order = list(np.random.default_rng([seed, 4]).permutation(keep))
    groups = [order[i::folds] for i in range(folds)]
    cfg = TrainConfig.from_json(bank.training["config"])
    parts = []
    for g in groups:
        rest = [L for L in keep if L not in g]
        b = train_bank(Dataset(train.name + "/cv", {L: train[L] for L in rest}), cfg)
        b = b.with_calibration(bank.calibration)
        nov = _novelty(b, Dataset(train.name, {L: train[L] for L in rest}), False)
        pos = np.concatenate([train[L].pos for L in g])
        parts.append((recognize(b, pos, False, novelty=nov), b.expected_lengths))
        log(f"  leave-letters-out: {''.join(g)} held out")
    recs = []
    chosen = None
    for p in grid:
        wrong = n = 0
        times = []
        for res, lens in parts:
            r = progress_records({}, res, None, lens, [p])[0]
            wrong += r["wrong_commit_share"] * r["n_sequences"]
            n += r["n_sequences"]
            if r["median_commit_pct"] is not None:
                times.append(r["median_commit_pct"])
        share = wrong / n
        recs.append(dict(_key("outofbank", "cv-heldout", "absolute"), kind="commit", gate=True,
                         min_progress=float(p), n_sequences=int(n), wrong_commit_share=share,
                         no_commit_share=1.0 - share, median_commit_pct=None))
        if chosen is None and share <= TARGET_WRONG:
            chosen = float(p)
    return recs, chosen


def records(key: dict, res: dict, y: np.ndarray | None) -> list[dict]:
    """Length records (when the letters are in the bank) and commit records (gate off, on)."""
    out = []
    n, T = res["top"].shape
    if y is not None:
        for f in FRACTIONS:
            t = max(1, int(np.floor(f * T + 0.5)))
            out.append(dict(key, kind="length", gate=False, fraction=f, prefix_samples=t,
                            n_sequences=int(n),
                            recognition_error=float(np.mean(res["top"][:, t - 1] != y))))
    for gate in (False, True):
        if gate and "known" not in res:
            continue
        letter, when = _commit(res, gate)
        done = when > 0
        wrong = done if y is None else done & (letter != y)
        out.append(dict(key, kind="commit", gate=gate, n_sequences=int(n),
                        wrong_commit_share=float(wrong.mean()),
                        no_commit_share=float((~done).mean()),
                        median_commit_pct=float(np.median(100.0 * when[done] / T))
                        if done.any() else None))
    return out


def remote_cost(bank, pos: np.ndarray) -> dict:
    """Median thread CPU time (us) of one ``Remote.observe`` (Protocol II, the calibrated
    filter) over letters ``pos`` (n, T, 2), without and with ``scales=SCALES``, alternating
    letter by letter in this process; and their ratio."""
    from ..protocols.remote import PROTOCOLS
    from ..recognition.adapt import SCALES

    remotes = {"plain": PROTOCOLS["II"](bank, adapt_tempo=False),
               "scaled": PROTOCOLS["II"](bank, adapt_tempo=False, scales=SCALES)}
    cost = {k: [] for k in remotes}
    for p in pos:
        v = np.gradient(p, bank.dt, axis=0)
        for k, r in remotes.items():
            r.reset()
            for t in range(len(p)):
                c0 = time.thread_time()
                r.observe(t * bank.dt, p[t], v[t])
                cost[k].append(time.thread_time() - c0)
    out = {k: 1e6 * float(np.median(v)) for k, v in cost.items()}
    out["ratio"] = out["scaled"] / out["plain"]
    return out


def _key(study, split, model, adapted_after=0, recorded=0, placed=False) -> dict:
    return {"study": study, "split": split, "model": model, "adapted_after": adapted_after,
            "recorded_per_letter": recorded, "placed": placed}


def _merge(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


# ----------------------------------------------------------------------------- the run
def _train(train: Dataset, quick: bool, scales):
    from ..cloud.train import TrainConfig, train_bank
    from ..recognition.calibrate import calibrate_temperature

    cfg = TrainConfig(max_iter=15) if quick else TrainConfig()
    bank = train_bank(train, cfg)
    cal = calibrate_temperature(train, cfg, dofs=(3.0,), duration_scales=scales)
    return bank.with_calibration({k: cal[k] for k in ("temperature", "dof", "duration_scale")})


def _novelty(bank, train: Dataset, relative: bool, scales=None) -> dict:
    from ..recognition.adapt import to_relative
    from ..recognition.novelty import calibrate_novelty

    pos = np.concatenate([train[L].pos for L in bank.labels])
    y = np.concatenate([np.full(train[L].n_demos, i) for i, L in enumerate(bank.labels)])
    x = features(to_relative(pos) if relative else pos, bank.dt, bank.kinds)
    return calibrate_novelty(bank, x, y, scales=scales)


def run(train: Dataset, inbank: Dataset, unseen: Dataset, quick: bool, seed: int,
        log=print, studies=STUDIES) -> dict:
    from ..recognition.adapt import SCALES, SpaceTracker, map_adapt, relative_bank, to_relative

    t0 = time.perf_counter()
    timings = {}
    scales = (1.0, 0.25) if quick else DURATION_SCALES
    bank = _train(train, quick, scales)
    rbank = relative_bank(bank)
    labels = list(bank.labels)
    timings["train_calibrate_s"] = time.perf_counter() - t0
    log(f"bank: {len(labels)} letters, {bank.recognizer_summary()} "
        f"({timings['train_calibrate_s']:.0f} s)")
    nov = {"absolute": _novelty(bank, train, False), "relative": _novelty(rbank, train, True)}
    recs: list[dict] = []
    ib = Seqs(inbank, labels)
    us = Seqs(unseen, labels)
    eval_reps = QUICK["eval_reps"] if quick else EVAL_REPS
    n_reps = np.array([(us.writer == us.writer[i]) & (us.y == us.y[i]) for i in
                       range(len(us))]).sum(1)
    ev = us.rep >= n_reps - eval_reps
    E = us.take(ev)
    pool = us.take(~ev)
    if not len(pool):
        raise DataError("the unseen writers need more than "
                        f"{eval_reps} repetition(s) of a letter: none is left for adaptation")

    if "writers" in studies:
        # -- writers: no adaptation, in-bank baseline
        t1 = time.perf_counter()
        for split, S in (("inbank", ib), ("unseen", E)):
            for model, b in (("absolute", bank), ("relative", rbank)):
                recs += records(_key("writers", split, model), recognize(
                    b, S.pos, model == "relative", novelty=nov[model]), S.y)
        log(f"writers, without adaptation ({time.perf_counter() - t1:.0f} s)")

        # -- adapted after n letters of the writer (recognized at pen-up)
        t1 = time.perf_counter()
        rng = np.random.default_rng(seed)
        parts = {n: [] for n in ADAPTED_AFTER if n > 0}
        for w in np.unique(E.writer):
            mine = np.flatnonzero(pool.writer == w)
            order = rng.permutation(mine)
            tracker = SpaceTracker(bank)
            inv = {}
            for j, i in enumerate(order[:max(ADAPTED_AFTER)]):
                r = recognize(rbank, pool.pos[i:i + 1], True, inverse=tracker.inverse)
                x = features(to_relative(pool.pos[i]), bank.dt, bank.kinds)
                tracker.observe(int(r["top"][0, -1]), x, confidence=float(r["ptop"][0, -1]))
                if j + 1 in parts:
                    inv[j + 1] = tracker.inverse.copy()
            sel = E.writer == w
            for n in parts:
                if n in inv:  # a writer with fewer pool letters adapts from what there is
                    parts[n].append((recognize(rbank, E.pos[sel], True, inverse=inv[n],
                                               novelty=nov["relative"]), E.y[sel]))
                else:
                    parts[n].append((recognize(rbank, E.pos[sel], True, inverse=tracker.inverse,
                                               novelty=nov["relative"]), E.y[sel]))
        for n, ps in parts.items():
            recs += records(_key("writers", "unseen", "relative", adapted_after=n),
                            _merge([p[0] for p in ps]), np.concatenate([p[1] for p in ps]))
        log(f"writers, adapted after {', '.join(map(str, parts))} letters "
            f"({time.perf_counter() - t1:.0f} s)")

        # -- MAP from k recorded letters per letter
        t1 = time.perf_counter()
        map_s, map_cpu = [], []
        for k in RECORDED:
            ps = []
            for w in np.unique(E.writer):
                rec = {}
                for m, L in enumerate(labels):
                    idx = np.flatnonzero((pool.writer == w) & (pool.y == m))
                    idx = idx[np.argsort(pool.rep[idx])][:k]
                    if len(idx):
                        rec[L] = Demos(L, pool.pos[idx], bank.dt, tuple(f"{w}#{i}" for i in idx))
                if not rec:
                    continue
                t2 = time.perf_counter()
                mb = map_adapt(rbank, Dataset("recorded", rec))
                map_s.append(time.perf_counter() - t2)
                map_cpu.append(mb.training["map_adaptation"]["cpu_seconds"])
                sel = E.writer == w
                ps.append((recognize(mb, E.pos[sel], True, novelty=nov["relative"]), E.y[sel]))
            recs += records(_key("writers", "unseen", "map", recorded=k),
                            _merge([p[0] for p in ps]), np.concatenate([p[1] for p in ps]))
        timings["map_adapt_s_max"] = max(map_s) if map_s else None
        timings["map_adapt_cpu_s_max"] = max(map_cpu) if map_cpu else None
        log(f"writers, MAP from {', '.join(map(str, RECORDED))} recorded letters per letter "
            f"({time.perf_counter() - t1:.0f} s; one adaptation <= {max(map_s):.2f} s wall, "
            f"{max(map_cpu):.2f} s CPU)")

    if "placement" in studies:
        # -- placement
        t1 = time.perf_counter()
        placed = place(ib.pos, np.random.default_rng([seed, 1]))
        for model, b in (("absolute", bank), ("relative", rbank)):
            recs += records(_key("placement", "inbank", model, placed=True), recognize(
                b, placed, model == "relative", novelty=nov[model]), ib.y)
            if "writers" in studies:
                recs += [dict(r, study="placement") for r in recs if r["study"] == "writers"
                         and r["split"] == "inbank" and r["model"] == model]
            else:
                recs += records(_key("placement", "inbank", model), recognize(
                    b, ib.pos, model == "relative", novelty=nov[model]), ib.y)
        # scale-invariant within the letter: every letter at every scale of SCALES, marginalized
        nov["scaled"] = _novelty(rbank, train, True, scales=SCALES)
        for placed_, pos in ((True, placed), (False, ib.pos)):
            recs += records(_key("placement", "inbank", "scaled", placed=placed_), recognize(
                rbank, pos, True, novelty=nov["scaled"], scales=SCALES), ib.y)
        timings["remote_update_cpu_us"] = remote_cost(bank, ib.pos[:4 if quick else 26])
        c = timings["remote_update_cpu_us"]
        log(f"placement ({time.perf_counter() - t1:.0f} s); one Remote update, thread CPU: "
            f"{c['plain']:.0f} us plain, {c['scaled']:.0f} us with {len(SCALES)} scales "
            f"({c['ratio']:.1f}x)")

    if "outofbank" in studies:
        # -- out of bank: 20 letters in the bank, the other 6 (quick: 1) out
        t1 = time.perf_counter()
        n_out = 1 if len(labels) < 26 else N_OUT
        out_letters = sorted(np.random.default_rng([seed, 2]).choice(labels, n_out, replace=False))
        keep = [L for L in labels if L not in out_letters]
        from ..cloud.train import TrainConfig, train_bank

        b20 = train_bank(Dataset(train.name + "/in", {L: train[L] for L in keep}),
                         TrainConfig.from_json(bank.training["config"]))
        b20 = b20.with_calibration(bank.calibration)  # the 26-letter bank's settings
        r20 = relative_bank(b20)
        nov20 = {"absolute": _novelty(b20, train, False), "relative": _novelty(r20, train, True)}
        in_sel = np.isin(E.y, [labels.index(L) for L in keep])
        y_in = np.array([keep.index(labels[m]) for m in E.y[in_sel]])
        noise_rng = np.random.default_rng([seed, 3])
        n_noise = 10 if quick else N_NOISE_MOTIONS
        T = E.pos.shape[1]
        tests = {"inbank": (E.pos[in_sel], y_in), "outofbank": (E.pos[~in_sel], None),
                 "scribble": (scribbles(n_noise, noise_rng, T), None),
                 "pause": (pauses(n_noise, noise_rng, T), None)}
        from ..recognition.novelty import PROGRESS_GRID

        for model, b in (("absolute", b20), ("relative", r20)):
            for split, (pos, y) in tests.items():
                res = recognize(b, pos, model == "relative", novelty=nov20[model])
                recs += records(_key("outofbank", split, model), res, y)
                if model == "absolute":  # the open-set trade-off: wait until min_progress
                    recs += progress_records(_key("outofbank", split, model), res, y,
                                             b20.expected_lengths, PROGRESS_GRID)
        log(f"out of bank: {''.join(out_letters)} left out ({time.perf_counter() - t1:.0f} s)")
        t1 = time.perf_counter()
        cv, chosen = leave_letters_out(train, keep, bank, seed, PROGRESS_GRID,
                                       2 if quick else CV_FOLDS, log)
        recs += cv
        log(f"leave-letters-out on the training letters: min_progress {chosen} "
            f"({time.perf_counter() - t1:.0f} s)")
    else:
        out_letters, chosen = [], None
    timings["total_s"] = time.perf_counter() - t0
    meta = {"letters": labels, "out_letters": out_letters, "quick": quick, "seed": seed,
            "min_progress": chosen,
            "n_train": {L: train[L].n_demos for L in labels}, "n_inbank": len(ib),
            "n_unseen_eval": len(E), "n_unseen_pool": len(pool),
            "unseen_writers": sorted(map(str, np.unique(E.writer))),
            "calibration": {k: bank.calibration[k] for k in ("temperature", "dof",
                                                              "duration_scale")},
            "timings": timings, "studies": list(studies)}
    return {"schema": SCHEMA, "meta": meta, "records": recs}


# ----------------------------------------------------------------------------- report
def _find(recs, kind, **kw):
    for r in recs:
        if r["kind"] == kind and all(r.get(k) == v for k, v in kw.items()):
            return r
    return None


def _err(recs, f, **kw):
    r = _find(recs, "length", fraction=f, **kw)
    return None if r is None else r["recognition_error"]


def _share(c):
    return None if c is None else 1.0 - c["no_commit_share"]


def out_of_bank_parts(recs, model: str, min_progress=None) -> list:
    """The values of :data:`OUT_OF_BANK`'s targets (None where not measured): the left-out
    letters' wrong commits and the in-bank letters' commits, wrong commits and median commit,
    with the gate and (if not None) the wait ``min_progress``."""
    kw = {} if min_progress is None else {"min_progress": min_progress}
    # the gate alone: the records without a wait
    rs = [r for r in recs if ("min_progress" in r) == (min_progress is not None)]
    c_out = _find(rs, "commit", study="outofbank", split="outofbank", model=model, gate=True,
                  **kw)
    c_in = _find(rs, "commit", study="outofbank", split="inbank", model=model, gate=True, **kw)
    return [None if c_out is None else c_out["wrong_commit_share"], _share(c_in),
            None if c_in is None else c_in["wrong_commit_share"],
            None if c_in is None else c_in["median_commit_pct"]]


def open_set_bound(recs) -> tuple[float, float] | None:
    """On the measured trade-off curve (absolute bank, gate, every wait): the fewest wrong
    commits on the left-out letters among the waits whose in-bank parts of
    :data:`OUT_OF_BANK` pass, and that wait; None if no wait passes them. Read off the test
    letters: a bound on what any choice of the wait could give, never a choice."""
    best = None
    for p in sorted({r["min_progress"] for r in recs if "min_progress" in r}):
        v = out_of_bank_parts(recs, "absolute", p)
        if all(t.passed(x) for t, x in zip(OUT_OF_BANK[1:], v[1:], strict=True)) and \
                v[0] is not None and (best is None or v[0] < best[1]):
            best = (float(p), float(v[0]))
    return best


def evaluate_targets(res: dict) -> list[dict]:
    recs = res["records"]
    out = []

    present = {r["study"] for r in recs}

    def target(t: Target, study: str, value, qualifier="", detail=""):
        if study not in present:  # a study not run (--studies) has no targets
            return
        name = t.text if not qualifier else f"{t.text} ({qualifier})"
        out.append({"name": name, "passed": t.passed(value), "value": value, "limit": t.bound,
                    "source": t.source, "detail": detail})

    def compound(qualifier: str, values, detail=""):
        """:data:`OUT_OF_BANK`: passes only if every part does."""
        if "outofbank" not in present:
            return
        parts = [{"name": t.text, "value": v, "limit": t.bound, "passed": t.passed(v),
                  "source": t.source} for t, v in zip(OUT_OF_BANK, values, strict=True)]
        out.append({"name": f"letters not in the bank ({qualifier}): <= 1 % wrong commits, "
                            "while the in-bank letters keep committing",
                    "passed": all(p["passed"] for p in parts), "value": values[0],
                    "limit": T_OUT_WRONG.bound, "parts": parts,
                    "source": "goal, issue 13 §3, with its cost to the in-bank letters",
                    "detail": detail})

    u3 = dict(study="writers", split="unseen", model="relative", adapted_after=3,
              recorded_per_letter=0)
    target(T_FULL_ERROR, "writers", _err(recs, 1.0, **u3))
    c = _find(recs, "commit", gate=True, **u3)
    if c is not None:
        target(T_COMMITTED, "writers", _share(c))
        target(T_WRONG, "writers", c["wrong_commit_share"])
    base = _err(recs, 0.3, study="writers", split="inbank", model="absolute")
    k3 = _err(recs, 0.3, study="writers", split="unseen", model="map", recorded_per_letter=3)
    gap = None if base is None or k3 is None else k3 - base
    target(T_RECORDED_GAP, "writers", gap, detail=f"{_f(k3)} vs {_f(base)}")
    pm = "scaled" if _find(recs, "length", study="placement", model="scaled") else "relative"
    for f in (0.3, 0.5):
        a = _err(recs, f, study="placement", model=pm, placed=True)
        b = _err(recs, f, study="placement", model=pm, placed=False)
        gap = None if a is None or b is None else a - b
        target(T_PLACEMENT_GAP, "placement", gap, f"{pm} model, at {f:.0%}",
               f"{_f(a)} vs {_f(b)}")
    for gate in (False, True):
        a = _find(recs, "commit", study="placement", model=pm, placed=True, gate=gate)
        b = _find(recs, "commit", study="placement", model=pm, placed=False, gate=gate)
        if a and b:
            target(T_PLACEMENT_WRONG, "placement",
                   round(a["wrong_commit_share"] - b["wrong_commit_share"], 12),
                   f"{pm}{', gate' if gate else ''}")
    for model in ("absolute", "relative"):
        if _find(recs, "commit", study="outofbank", split="outofbank", model=model, gate=True):
            compound(f"{model}, gate", out_of_bank_parts(recs, model))
    p = res["meta"].get("min_progress", "absent")
    if p != "absent":
        values = [None] * len(OUT_OF_BANK) if p is None else out_of_bank_parts(
            recs, "absolute", p)
        bound = open_set_bound(recs)
        compound(f"absolute, gate, the wait from leave-letters-out on the training letters: "
                 f"min_progress {p}", values,
                 "bound on this data: " + (
                     "no wait keeps the in-bank letters committing" if bound is None else
                     f"{bound[1]:.3f} wrong at best (min_progress {bound[0]:g}, read off the "
                     "test letters, not a choice)"))
    return out


def _f(v, spec=".3f"):
    return "-" if v is None else format(v, spec)


def target_lines(targets: list[dict]) -> list[str]:
    """One ``PASS:``/``FAIL:`` line per target, with its source; a compound target's parts
    each on a line of their own beneath it."""
    lines = []
    for t in targets:
        v = t["value"]
        lines.append(f"{'PASS' if t['passed'] else 'FAIL'}: {t['name']} "
                     f"({_f(v) if isinstance(v, float) else '-' if v is None else v}) "
                     f"[{t['source']}]" + (f" {t['detail']}" if t.get("detail") else ""))
        for p in t.get("parts", ()):
            pv = p["value"]
            lines.append(f"    {'pass' if p['passed'] else 'FAIL'}: {p['name']} "
                         f"({_f(pv) if isinstance(pv, float) else '-' if pv is None else pv}) "
                         f"[{p['source']}]")
    return lines


def report_lines(res: dict) -> list[str]:
    recs = res["records"]
    lines = [f"# teleseg bench writers ({res['meta']['source']})", ""]
    head = ("| study | split | model | after | k | placed | err 30 % | err 50 % | err 100 % | "
            "commit: wrong / none / median % | with gate: wrong / none / median % |")
    lines += [head, "|" + "---|" * 11]
    seen = set()
    for r in recs:
        if "min_progress" in r:
            continue
        key = tuple(r[k] for k in ("study", "split", "model", "adapted_after",
                                   "recorded_per_letter", "placed"))
        if key in seen:
            continue
        seen.add(key)
        kw = dict(zip(("study", "split", "model", "adapted_after", "recorded_per_letter",
                       "placed"), key, strict=True))
        errs = [_f(_err(recs, f, **kw)) for f in FRACTIONS]
        cells = []
        for gate in (False, True):
            c = _find(recs, "commit", gate=gate, **kw)
            cells.append("-" if c is None else f"{c['wrong_commit_share']:.3f} / "
                         f"{c['no_commit_share']:.3f} / {_f(c['median_commit_pct'], '.0f')}")
        lines.append(f"| {' | '.join(map(str, key))} | {' | '.join(errs)} | "
                     f"{' | '.join(cells)} |")
    lines.append("")
    curve = [r for r in recs if "min_progress" in r]
    if curve:
        lines += ["Out of bank, the open-set trade-off (absolute 20-letter bank, gate, the "
                  "calibrated rule waits until the top letter is min_progress through; "
                  f"min_progress chosen by leave-letters-out on the training letters: "
                  f"{res['meta'].get('min_progress')}):", "",
                  "| min_progress | held-out training letters (CV): committed | out of bank: "
                  "wrong | scribble: wrong | pause: wrong | in bank: wrong / none / median % |",
                  "|" + "---|" * 6]
        for p in sorted({r["min_progress"] for r in curve}):
            def cell(split, p=p):
                c = _find(curve, "commit", split=split, min_progress=p)
                return "-" if c is None else f"{c['wrong_commit_share']:.3f}"
            ib = _find(curve, "commit", split="inbank", min_progress=p)
            ibc = "-" if ib is None else (f"{ib['wrong_commit_share']:.3f} / "
                                          f"{ib['no_commit_share']:.3f} / "
                                          f"{_f(ib['median_commit_pct'], '.0f')}")
            lines.append(f"| {p:g} | {cell('cv-heldout')} | {cell('outofbank')} | "
                         f"{cell('scribble')} | {cell('pause')} | {ibc} |")
        lines.append("")
    lines += target_lines(res.get("targets", []))
    return lines


# ----------------------------------------------------------------------------- entry point
def parse_args(argv):
    p = argparse.ArgumentParser(prog="teleseg bench writers",
                                description=__doc__.split("\n")[0])
    p.add_argument("--train", default=None, help="CSV folder of the training writers")
    p.add_argument("--test", default=None, help="CSV folder of the unseen writers")
    p.add_argument("--quick", action="store_true",
                   help="5 letters, few writers; never fails on targets")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--studies", default=",".join(STUDIES),
                   help="comma-separated, of " + ", ".join(STUDIES) + " (default: all)")
    p.add_argument("--json", type=Path, default=None, help="write the JSON record here")
    p.add_argument("--out", type=Path, default=None, help="markdown and JSON here")
    a = p.parse_args(argv)
    if (a.train is None) != (a.test is None):
        p.error("--train and --test go together")
    if a.seed < 0:
        p.error("--seed must be >= 0")
    a.studies = tuple(v.strip() for v in a.studies.split(",") if v.strip())
    bad = [v for v in a.studies if v not in STUDIES]
    if bad or not a.studies:
        p.error(f"--studies: unknown {', '.join(bad) or '(none given)'}; "
                f"choose among {', '.join(STUDIES)}")
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    start = time.perf_counter()
    q = dict(QUICK) if a.quick else {
        "letters": LETTERS, "train_writers": TRAIN_WRITERS, "train_reps": TRAIN_REPS,
        "inbank_reps": INBANK_REPS, "test_writers": TEST_WRITERS, "test_reps": TEST_REPS,
        "eval_reps": EVAL_REPS}
    try:
        train, inbank, unseen, source = _writer_sets(a, q)
        if a.quick and a.train is not None:
            keep = train.labels[:len(QUICK["letters"])]
            train = Dataset(train.name, {L: train[L] for L in keep})
            inbank = Dataset(inbank.name, {L: inbank[L] for L in inbank.labels if L in keep})
            unseen = Dataset(unseen.name, {L: unseen[L] for L in unseen.labels if L in keep})
    except (DataError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        import threadpoolctl

        limits = threadpoolctl.threadpool_limits(limits=1)
    except ImportError:  # pragma: no cover
        import contextlib

        limits = contextlib.nullcontext()
    with limits:
        try:
            res = run(train, inbank, unseen, a.quick, a.seed, studies=a.studies)
        except DataError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    res["meta"]["source"] = source
    res["targets"] = evaluate_targets(res)
    res["meta"]["wall_s"] = time.perf_counter() - start
    lines = report_lines(res) + [f"wall time: {res['meta']['wall_s']:.0f} s"]
    print("\n".join(lines))
    for path in [a.json] + ([a.out / "writers_bench.json"] if a.out else []):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(res, indent=1) + "\n")
    if a.out:
        (a.out / "writers_bench.md").write_text("\n".join(lines) + "\n")
    if a.quick:
        return 0
    return 0 if all(t["passed"] for t in res["targets"]) else 1


def recognition_hook(bench_main):
    """Wraps the recognition bench's ``main`` so that ``teleseg bench recognition --study
    writers [options]`` runs this bench with those options (the recognition bench's one hook
    line)."""
    import functools

    @functools.wraps(bench_main)
    def wrapped(argv=None):
        args = list(sys.argv[1:] if argv is None else argv)
        if args[:2] == ["--study", "writers"]:
            return main(args[2:])
        if args[:1] == ["--study=writers"]:
            return main(args[1:])
        return bench_main(argv)

    return wrapped


if __name__ == "__main__":
    sys.exit(main())
