"""Runs the recognition benchmark: trains and calibrates, builds the test sets, spreads the
methods' tasks over worker processes (any start method) and collects the records."""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np

from ...data.dataset import DataError, Dataset
from ...data.features import features
from .commits import commit_records
from .context import Context, init_worker
from .methods import (
    DTW_CHUNK,
    DTW_STRIDE,
    HMMLEARN_CHUNK,
    METHODS,
    QUICK_DTW_STRIDE,
    TELESEG_CHUNK,
    Chunk,
    _dtw_task,
    _hmmlearn_fit_task,
    _hmmlearn_task,
    _teleseg_task,
    _timed_task,
    dtw_check,
)
from .report import SCHEMA
from .splits import (
    CONDITIONS,
    N_DRAWS,
    NOISE_HALF_WIDTH,
    SPLITS,
    make_test_set,
    paper_sensor,
    prefix_lengths,
)
from .stats import _merge, length_records
from .tempo import QUICK_TEMPOS, TEMPOS, _tempo_task

FRACTIONS = tuple(round(0.05 * i, 2) for i in range(21))
QUICK_FRACTIONS = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)


START_METHOD = "forkserver"
"""The workers' start method: not ``fork``, whose children of a process that already ran an
OpenMP pool (scikit-learn's k-means in training) may deadlock; the context reaches the workers
through the pool's initializer either way."""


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


def calibrations_ahead(trains: list[Dataset], jobs: int, seed: int) -> list:
    """Futures of :func:`~teleseg.recognition.calibrate.calibrate_sensors` for each training
    set of ``trains`` (the paper's split, then the random ones), computed one after the other
    in the calibration's process pool (:func:`~teleseg.pool.process_pool`),
    in the background: the next split is calibrated while this process evaluates the last,
    both cores busy. Cancel those not started (``f.cancel()``) to stop early."""
    from ...cloud.train import TrainConfig
    from ...pool import process_pool

    cfg = TrainConfig()
    queue = ThreadPoolExecutor(1, thread_name_prefix="calibrations")
    futs = [queue.submit(_calibrate, t, cfg, jobs, seed, process_pool(jobs)) for t in trains]
    queue.shutdown(wait=False)
    return futs


def _calibrate(train: Dataset, cfg, jobs: int, seed: int, pool=None) -> dict:
    """:func:`~teleseg.recognition.calibrate.calibrate_sensors` of ``train`` for the paper's
    sensor (``pool``: its executor, None: its default)."""
    from ...recognition.calibrate import calibrate_sensors

    sensor = paper_sensor(tuple(cfg.kinds), train[train.labels[0]].n_dims)
    return calibrate_sensors(train, cfg, sensor, jobs, seed, pool=pool)


def run(train: Dataset, tests: dict[str, Dataset], quick: bool, seed: int, jobs: int,
        synth_draws: int = 1, log=print, start_method: str = START_METHOD,
        lean: bool = False, calibrations=None) -> dict:
    """The whole benchmark on ``train`` and the test sets of each split (``tests``: split ->
    Dataset); the records, commit and tempo records and their meta data (see
    :mod:`teleseg.bench.recognition`). ``start_method``: of the worker processes (``jobs > 1``),
    ``fork``, ``forkserver`` or ``spawn``; the records do not depend on it. ``lean``: the
    held-out recognition errors only (no in-sample split, synthesis, noise-aware variants,
    tempo study or checks; what a random split needs, ``tests`` with ``heldout`` only).
    ``calibrations``: a future of ``train``'s :func:`calibrate_sensors` (from
    :func:`calibrations_ahead`), else calibrated here."""
    from ...cloud.train import TrainConfig, train_bank

    timings = {}
    t0 = time.perf_counter()
    cfg = TrainConfig()
    # the recognizer's confidence, calibrated on the training demonstrations alone (2-fold
    # cross-validation), once for each sensor the Remote may have: in the calibration's
    # worker processes (jobs > 1) while this one trains the bank (calibrate_s: the wait after)
    if calibrations is None and jobs > 1:
        calibrations = calibrations_ahead([train], jobs, seed)[0]
    bank = train_bank(train, cfg)
    timings["train_bank_s"] = time.perf_counter() - t0
    calibrations = _calibrate(train, cfg, jobs, seed) if calibrations is None \
        else calibrations.result()  # (calibrated in the worker processes meanwhile)
    temperatures = {k: c["temperature"] for k, c in calibrations.items()}
    dofs = {k: c["dof"] for k, c in calibrations.items()}
    duration_scales = {k: c["duration_scale"] for k, c in calibrations.items()}
    timings["calibrate_s"] = time.perf_counter() - t0 - timings["train_bank_s"]
    log(f"recognizer calibration (2-fold CV on the training demonstrations): temperature "
        f"clean {temperatures['clean']:.3g}, noisy {temperatures['noisy']:.3g}; emission dof "
        f"(None: Gaussian) clean {dofs['clean']}, noisy {dofs['noisy']}; duration spreads "
        f"x{duration_scales['clean']:g} clean, x{duration_scales['noisy']:g} noisy")
    labels = list(bank.labels)
    L = len(labels)
    splits = ("heldout",) if lean else SPLITS
    seqs = np.random.SeedSequence(seed).spawn(len(SPLITS))
    ts = {s: make_test_set(s, tests[s], labels, bank.kinds, np.random.default_rng(seqs[i]))
          for i, s in enumerate(splits)}
    T = ts["heldout"].x_clean.shape[1]
    if not lean and ts["insample"].x_clean.shape[1] != T:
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
    ctx = Context(bank=bank, calibrations=calibrations, tests=ts, prefix_lengths=tl,
                  train_x=train_x, dtw_stride=stride, dtw_scale=scale,
                  dtw_refs=refs.astype(np.float32), dtw_ref_y=ref_y)
    try:
        import hmmlearn  # noqa: F401

        have_hmmlearn = True
    except ImportError:  # pragma: no cover - optional
        have_hmmlearn = False
        log("hmmlearn not installed: skipping the hmmlearn baselines")

    t1 = time.perf_counter()
    init_worker(ctx)  # this process's own tasks (--jobs 1, the DTW check)
    if jobs > 1:
        from ...pool import mp_context

        mp = mp_context() if start_method == "forkserver" else \
            multiprocessing.get_context(start_method)
        ex = ProcessPoolExecutor(jobs, mp_context=mp, initializer=init_worker, initargs=(ctx,))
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
        for split in splits:
            for cond in CONDITIONS:
                n = ts[split].n(cond)
                n_syn = 0 if lean else len(ts[split].y) * (1 if cond == "clean" else
                                                           synth_draws)
                work.append((n + n_syn, n, _teleseg_task, ("teleseg", split, cond),
                             cond == "noisy", n_syn, TELESEG_CHUNK))
                if cond == "clean" and not lean:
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
        tempo_futs = [] if lean else [
            ex.submit(_tempo_task, tempo, k, k == duration_scales["clean"], seed)
            for tempo in (QUICK_TEMPOS if quick else TEMPOS) for k in scales]
        hml_params = [f.result() for f in fit_futs]
        timings["hmmlearn_fit_done_s"] = time.perf_counter() - t1
        if have_hmmlearn:
            for split in splits:
                for cond in CONDITIONS:
                    variants = [("hmmlearn", False)] + ([("hmmlearn-noiseaware", True)]
                                                        if cond == "noisy" and not lean
                                                        else [])
                    for name, na in variants:
                        for lo, hi in _chunks(ts[split].n(cond), HMMLEARN_CHUNK):
                            futures.append(ex.submit(_timed_task, _hmmlearn_task,
                                                     (name, split, cond), lo, hi, hml_params,
                                                     na))
        chunks = [f.result() for f in futures]
        tempo_out = [f.result() for f in tempo_futs]
        dtw_diff = None if lean else dtw_check()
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
        for split in splits:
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
        "n_test_demos": {s: int(len(ts[s].y)) for s in splits},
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
    groups = {(s, c): ts[s].demos(c) for s in splits for c in CONDITIONS}
    return {"schema": SCHEMA, "meta": meta, "records": records, "commit": commits,
            "tempo": tempo_records, "tempo_commit": tempo_commits, "_raw": raw,
            "_groups": groups}
