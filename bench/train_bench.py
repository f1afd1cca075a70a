#!/usr/bin/env python
"""Training benchmark: the teleseg model bank against hmmlearn on 2Dletters.

Usage::

    python bench/train_bench.py [--data DIR] [--quick] [--repeats N] [--json PATH] [--out DIR]

What it measures, in one process, with BLAS pinned to one thread (the environment variables
below are set before numpy is imported, and ``threadpoolctl.threadpool_limits(1)`` is applied
on top when threadpoolctl is installed):

* **teleseg bank**: :func:`teleseg.cloud.train.train_bank` with the default
  :class:`~teleseg.cloud.train.TrainConfig` on the paper's training split (8 demonstrations per
  letter, ``ds.split(8)[0]``), features pos+vel at the files' ``dt``; the whole bank (batched
  HSMM EM for all letters + GMMs + stationary-point segments) and its HSMM part
  (``bank.training['timings']['hsmm_s']``).
* **teleseg fit_hsmm**: :func:`teleseg.models.hsmm.fit_hsmm` called directly on the same
  feature array (the bank does not keep its HMM-stage transition matrix); timed too, and used to
  score the bank's HMM stage.
* **teleseg GaussianHMM**: :class:`teleseg.models.hmm.GaussianHMM`, one model per letter (the
  unbatched path).
* **hmmlearn GaussianHMM**: ``covariance_type="full"``, one model per letter, same ``K``,
  ``n_iter = max_iter``, ``tol = TrainConfig.tol * n_samples`` (hmmlearn's ``tol`` is in nats
  per model, teleseg's in nats per sample), left-to-right topology (``startprob = [1, 0, ..]``,
  ``transmat`` from :func:`~teleseg.models.hmm.topology_matrix`; zeros stay zeros under
  Baum-Welch), ``params="stmc"``. By default (``--hmmlearn-init teleseg``) it starts from
  teleseg's time-sliced means and covariances (``init_params=""``) and uses teleseg's covariance
  prior as ``covars_prior`` (``covars_weight=1``, which makes hmmlearn's full-covariance M-step
  ``(psi + S_k) / N_k``, exactly teleseg's), so both libraries run the same EM from the same
  start and the comparison is about the implementation. ``--hmmlearn-init mc`` lets hmmlearn
  initialise means (k-means) and covariances itself. Both of hmmlearn's forward-backward
  implementations are timed (``"log"``, its default, and ``"scaling"``).

All log-likelihoods are computed by the same scorer, teleseg's
:func:`teleseg.models.hmm.forward_filter` on each fitted HMM's parameters (for the bank: the
HMM stage, ``fit_hsmm(...).hmm``), summed over the training demonstrations and divided by the
number of training samples; the penalized objective adds teleseg's covariance log-prior (what
both EMs maximise). hmmlearn's own ``score`` is used as a cross-check of the scorer.

Targets (printed as PASS/FAIL lines): the whole bank trains in <= 5 s on this (2-core) machine;
teleseg's per-model HMM is no slower than hmmlearn per model (median fit time over letters,
against the faster of hmmlearn's two implementations, the default one reported as well).

``--quick``: 3 letters (2Dletters if found, else the embedded generator with
``generate_dataset(letters="ABC", n_demos=4, n_samples=100)``), ``max_iter=3``, 1 repeat; exits 0
whatever the targets say. Without ``--quick`` a missing data set is an error (exit 2) and a
missed target exits 1. ``--out DIR`` writes ``train_bench.md``, ``train_bench.json`` and the last
trained ``bank.tsb`` into DIR.

JSON record (``--json PATH``), one object with keys:

``schema`` (``"teleseg.train_bench/1"``), ``quick`` (bool), ``dataset`` (name), ``data_root``
(str or null), ``n_letters``, ``n_demos`` (per letter), ``n_samples`` (per demonstration),
``n_features``, ``n_states``, ``max_iter``, ``tol`` (per sample), ``hmmlearn_tol`` (per model),
``hmmlearn_init``, ``repeats``, ``blas`` (list of threadpoolctl records: ``user_api``,
``internal_api``, ``version``, ``num_threads``, ``filepath``), ``versions`` (python, numpy,
hmmlearn, teleseg, machine, cpus), ``loadavg_before`` and ``loadavg_after`` (1/5/15-minute
load averages, or null), ``bank_total_s`` and ``bank_hsmm_s`` (medians over repeats),
``bank_total_runs_s`` and ``bank_hsmm_runs_s`` (every repeat), ``methods`` (see below),
``targets`` (``bank_total_max_s``, ``bank_total_ok``, ``per_model_ok``,
``per_model_reference``), ``scorer_check_max_abs_diff`` (per sample, teleseg scorer vs
hmmlearn ``score``).

``methods`` maps ``teleseg_bank``, ``teleseg_fit_hsmm``, ``teleseg_hmm``, ``hmmlearn_log`` and
``hmmlearn_scaling`` (the last two absent without hmmlearn) to objects with ``total_s`` (median
over repeats of the time to train all letters), ``per_model_s`` (median over letters of each
letter's median fit time; for the batched methods total / n_letters), ``runs_s`` (total per
repeat), ``ratio_total_vs_hmmlearn`` and ``ratio_per_model_vs_hmmlearn`` (against
``hmmlearn_log``; null without hmmlearn), ``n_iter_mean``, ``n_iter_min``, ``n_iter_max``,
``n_converged``, ``loglik_per_sample`` and ``objective_per_sample`` (mean over letters; for
``teleseg_bank`` those of its HMM stage, from ``teleseg_fit_hsmm``),
``loglik_per_sample_by_letter``, ``objective_per_sample_by_letter`` and ``n_iter_by_letter``.
"""

# ruff: noqa: E402
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import contextlib
import json
import logging
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from teleseg.bench import baselines
from teleseg.bench.targets import TRAIN_BANK_S
from teleseg.cloud.train import TrainConfig, train_bank
from teleseg.data.dataset import DataError, Dataset
from teleseg.data.features import features
from teleseg.data.letters2d import ENV_VAR, available, load_2dletters
from teleseg.models import hmm as hmm_mod
from teleseg.models.gaussian import log_mvn
from teleseg.models.hsmm import fit_hsmm

try:
    import threadpoolctl
except ImportError:  # pragma: no cover - optional
    threadpoolctl = None

try:
    import hmmlearn
    import hmmlearn.hmm
except ImportError:  # pragma: no cover - optional
    hmmlearn = None

REPO_ROOT = Path(__file__).resolve().parents[1]
BANK_TARGET_S = TRAIN_BANK_S.bound  # teleseg.bench.targets: every target once
SCHEMA = "teleseg.train_bench/1"
N_TRAIN = 8
QUICK_LETTERS = "ABC"


# --------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------
def blas_info() -> list[dict]:
    if threadpoolctl is None:
        return []
    keys = ("user_api", "internal_api", "version", "num_threads", "filepath")
    return [{k: d.get(k) for k in keys} for d in threadpoolctl.threadpool_info()]


def blas_lines(info: list[dict]) -> list[str]:
    env = " ".join(f"{v}={os.environ.get(v)}" for v in
                   ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"))
    lines = [f"BLAS env: {env}"]
    if threadpoolctl is None:
        lines.append("threadpoolctl not installed: relying on the environment variables only")
    for d in info:
        lines.append(f"  {d['user_api']}/{d['internal_api']} {d['version']} "
                     f"num_threads={d['num_threads']} ({Path(str(d['filepath'])).name})")
    return lines


def _loadavg() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (OSError, AttributeError):  # pragma: no cover - not on every platform
        return None


def versions() -> dict:
    import teleseg

    return {"python": platform.python_version(), "numpy": np.__version__,
            "hmmlearn": getattr(hmmlearn, "__version__", None),
            "teleseg": getattr(teleseg, "__version__", None),
            "machine": platform.machine(), "cpus": os.cpu_count()}


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------
def default_root() -> Path:
    env = os.environ.get(ENV_VAR)
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data" / "2Dletters"


def load_data(root: Path, quick: bool) -> tuple[Dataset, str | None]:
    """Training split (8 demos per letter) of 2Dletters, or the generator in quick mode."""
    if quick:
        if all((root / f"{L}.mat").is_file() for L in QUICK_LETTERS):
            ds = load_2dletters(root, letters=tuple(QUICK_LETTERS))
            return ds.split(N_TRAIN)[0], str(root)
        from teleseg.data.generator import generate_dataset

        return generate_dataset(letters=QUICK_LETTERS, n_demos=4, n_samples=100), None
    if not available(root):
        raise DataError(f"2Dletters not found at {root}: pass --data DIR or set {ENV_VAR} "
                        f"(or run `teleseg data fetch`)")
    return load_2dletters(root).split(N_TRAIN)[0], str(root)


def feature_array(ds: Dataset, kinds) -> np.ndarray:
    """(M, N, T, D) features, every letter with the same number of demos (as after split)."""
    ns = {ds[L].n_demos for L in ds.labels}
    if len(ns) != 1:
        raise DataError(f"letters have different numbers of demonstrations {sorted(ns)}")
    return np.stack([features(ds[L].pos, ds.dt, kinds) for L in ds.labels])


# --------------------------------------------------------------------------------------------
# Scoring (one scorer for every method)
# --------------------------------------------------------------------------------------------
def score_per_sample(x: np.ndarray, pi, A, mu, cov, reg: float) -> tuple[np.ndarray, np.ndarray]:
    """Plain and penalized training log-likelihood per sample, per model, shape (M,) each.

    ``x`` (M, N, T, D); parameters stacked over the M models. Uses teleseg's forward filter.
    """
    M, N, T, _ = x.shape
    K = mu.shape[-2]
    ll = log_mvn(x, mu[:, None], cov[:, None])
    res = hmm_mod.forward_filter(pi[:, None], A[:, None], ll)
    loglik = res.marginal_loglik.sum(1)
    prior = hmm_mod.CovariancePrior.from_data(x, np.ones((M, N)), K, reg)
    obj = loglik + prior.log_prior(cov)
    return loglik / (N * T), obj / (N * T)


# --------------------------------------------------------------------------------------------
# Per-model fits
# --------------------------------------------------------------------------------------------
def fit_teleseg_hmm(xm: np.ndarray, cfg: TrainConfig):
    model = hmm_mod.GaussianHMM(n_states=cfg.n_states, topology="left-to-right", reg=cfg.reg,
                                max_iter=cfg.max_iter, tol=cfg.tol).fit(xm)
    p = model.params_
    return (p.initial_probs, p.transition_matrix, p.means, p.covs), model.n_iter_, \
        model.converged_


def fit_hmmlearn(xm: np.ndarray, cfg: TrainConfig, implementation: str, init: str):
    model = baselines.fit_hmmlearn(xm, cfg.n_states, cfg.reg, cfg.max_iter, cfg.tol,
                                   implementation, init)
    params = (model.startprob_, model.transmat_, model.means_, model.covars_)
    # monitor_.converged is also True when the iteration cap is hit: test the tolerance itself
    h = list(model.monitor_.history)
    converged = len(h) >= 2 and h[-1] - h[-2] < model.monitor_.tol
    return params, int(model.monitor_.iter), bool(converged), model


def time_per_model(fit, x: np.ndarray):
    """Fit every letter; returns per-letter times, stacked params, n_iter, converged, extras."""
    times, params, iters, conv, extra = [], [], [], [], []
    for xm in x:
        t0 = time.perf_counter()
        out = fit(xm)
        times.append(time.perf_counter() - t0)
        params.append(out[0])
        iters.append(out[1])
        conv.append(out[2])
        extra.append(out[3:] if len(out) > 3 else ())
    stacked = tuple(np.stack([np.asarray(p[i], float) for p in params]) for i in range(4))
    return np.array(times), stacked, np.array(iters), np.array(conv), extra


# --------------------------------------------------------------------------------------------
# Benchmark
# --------------------------------------------------------------------------------------------
def _by_letter(labels, values) -> dict:
    return {L: float(v) for L, v in zip(labels, values, strict=True)}


def run(ds: Dataset, cfg: TrainConfig, repeats: int, hmmlearn_init: str) -> dict:
    labels = ds.labels
    M = len(labels)
    x = feature_array(ds, cfg.kinds)
    _, N, T, D = x.shape
    have_hml = hmmlearn is not None
    if have_hml:
        logging.getLogger("hmmlearn").setLevel(logging.ERROR)  # "not converging" on MAP steps

    bank_runs, hsmm_runs, fit_hsmm_runs = [], [], []
    per = {"teleseg_hmm": [], "hmmlearn_log": [], "hmmlearn_scaling": []}
    last: dict = {}
    for _ in range(repeats):
        t0 = time.perf_counter()
        bank = train_bank(ds, cfg)
        bank_runs.append(time.perf_counter() - t0)
        hsmm_runs.append(bank.training["timings"]["hsmm_s"])
        last["bank"] = bank

        t0 = time.perf_counter()
        fit = fit_hsmm(x, cfg.n_states, np.ones((M, N)), reg=cfg.reg, max_iter=cfg.max_iter,
                       tol=cfg.tol, duration_kind=cfg.duration_kind,
                       duration_margin=cfg.duration_margin,
                       min_duration_cv=cfg.min_duration_cv)
        fit_hsmm_runs.append(time.perf_counter() - t0)
        last["fit_hsmm"] = fit

        out = time_per_model(lambda xm: fit_teleseg_hmm(xm, cfg), x)
        per["teleseg_hmm"].append(out[0])
        last["teleseg_hmm"] = out
        if have_hml:
            for impl in ("log", "scaling"):
                out = time_per_model(lambda xm, i=impl: fit_hmmlearn(xm, cfg, i, hmmlearn_init),
                                     x)
                per[f"hmmlearn_{impl}"].append(out[0])
                last[f"hmmlearn_{impl}"] = out

    def summary(ll, obj, iters, conv):
        return {"n_iter_mean": float(np.mean(iters)), "n_iter_min": int(np.min(iters)),
                "n_iter_max": int(np.max(iters)), "n_converged": int(np.sum(conv)),
                "loglik_per_sample": float(np.mean(ll)),
                "objective_per_sample": float(np.mean(obj)),
                "loglik_per_sample_by_letter": _by_letter(labels, ll),
                "objective_per_sample_by_letter": _by_letter(labels, obj),
                "n_iter_by_letter": {L: int(v) for L, v in zip(labels, iters, strict=True)}}

    methods: dict[str, dict] = {}
    fit = last["fit_hsmm"]
    hp = fit.hmm
    ll, obj = score_per_sample(x, hp.initial_probs, hp.transition_matrix, hp.means, hp.covs,
                               cfg.reg)
    bank = last["bank"]
    b_iters = np.array([bank.training["n_iter"][L] for L in labels])
    b_conv = np.array([bank.training["converged"][L] for L in labels])
    bank_med = statistics.median(bank_runs)
    methods["teleseg_bank"] = {"total_s": bank_med, "per_model_s": bank_med / M,
                               "runs_s": bank_runs, **summary(ll, obj, b_iters, b_conv)}
    fh_med = statistics.median(fit_hsmm_runs)
    methods["teleseg_fit_hsmm"] = {"total_s": fh_med, "per_model_s": fh_med / M,
                                   "runs_s": fit_hsmm_runs,
                                   **summary(ll, obj, fit.n_iter, fit.converged)}
    scorer_diff = None
    for name, runs in per.items():
        if not runs:
            continue
        times = np.array(runs)  # (repeats, M)
        _, params, iters, conv, extra = last[name]
        ll, obj = score_per_sample(x, *params, cfg.reg)
        methods[name] = {"total_s": float(np.median(times.sum(1))),
                         "per_model_s": float(np.median(np.median(times, 0))),
                         "runs_s": [float(t) for t in times.sum(1)],
                         **summary(ll, obj, iters, conv)}
        if name.startswith("hmmlearn"):
            own = np.array([e[0].score(xm.reshape(N * T, D), lengths=[T] * N) / (N * T)
                            for e, xm in zip(extra, x, strict=True)])
            d = float(np.max(np.abs(own - ll)))
            scorer_diff = d if scorer_diff is None else max(scorer_diff, d)
    ref = methods.get("hmmlearn_log")
    for m in methods.values():
        m["ratio_total_vs_hmmlearn"] = m["total_s"] / ref["total_s"] if ref else None
        m["ratio_per_model_vs_hmmlearn"] = m["per_model_s"] / ref["per_model_s"] if ref else None

    per_model_ok = None
    reference = None
    if have_hml:
        reference = min(("hmmlearn_log", "hmmlearn_scaling"),
                        key=lambda k: methods[k]["per_model_s"])
        per_model_ok = methods["teleseg_hmm"]["per_model_s"] <= methods[reference]["per_model_s"]
    return {
        "schema": SCHEMA, "dataset": ds.name, "n_letters": M, "n_demos": N, "n_samples": T,
        "n_features": D, "n_states": cfg.n_states, "max_iter": cfg.max_iter, "tol": cfg.tol,
        "hmmlearn_tol": cfg.tol * N * T, "hmmlearn_init": hmmlearn_init, "repeats": repeats,
        "bank_total_s": bank_med, "bank_hsmm_s": statistics.median(hsmm_runs),
        "bank_total_runs_s": bank_runs, "bank_hsmm_runs_s": hsmm_runs,
        "methods": methods,
        "targets": {"bank_total_max_s": BANK_TARGET_S,
                    "bank_total_ok": bank_med <= BANK_TARGET_S,
                    "per_model_ok": per_model_ok, "per_model_reference": reference},
        "scorer_check_max_abs_diff": scorer_diff,
        "_bank": bank,
    }


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------
LABELS = {
    "teleseg_bank": "teleseg bank, train_bank (batched HSMM + GMM + segments)",
    "teleseg_fit_hsmm": "teleseg fit_hsmm (batched, HMM stage + durations)",
    "teleseg_hmm": "teleseg GaussianHMM, per model",
    "hmmlearn_log": "hmmlearn GaussianHMM, per model (implementation=log)",
    "hmmlearn_scaling": "hmmlearn GaussianHMM, per model (implementation=scaling)",
}


def _ratio(v):
    return "n/a" if v is None else f"{v:.2f}x"


def report_lines(rec: dict) -> list[str]:
    M = rec["n_letters"]
    lines = [
        f"data: {rec['dataset']}: {M} letters x {rec['n_demos']} demos x {rec['n_samples']} "
        f"samples, {rec['n_features']} features (pos+vel); K={rec['n_states']}, "
        f"max_iter={rec['max_iter']}, tol={rec['tol']:g}/sample "
        f"(hmmlearn tol={rec['hmmlearn_tol']:g}/model, init={rec['hmmlearn_init']}); "
        f"repeats={rec['repeats']} (median)",
        "",
        "| method | total s | per model s | total vs hmmlearn | per model vs hmmlearn "
        "| EM iters mean (min-max) | converged | loglik/sample | objective/sample |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for key, m in rec["methods"].items():
        per_note = " (total/M)" if key.startswith("teleseg_bank") or key == "teleseg_fit_hsmm" \
            else ""
        ll_note = " (HMM stage)" if key == "teleseg_bank" else ""
        lines.append(
            f"| {LABELS[key]} | {m['total_s']:.3f} | {m['per_model_s']:.4f}{per_note} "
            f"| {_ratio(m['ratio_total_vs_hmmlearn'])} "
            f"| {_ratio(m['ratio_per_model_vs_hmmlearn'])} "
            f"| {m['n_iter_mean']:.1f} ({m['n_iter_min']}-{m['n_iter_max']}) "
            f"| {m['n_converged']}/{M} | {m['loglik_per_sample']:.4f}{ll_note} "
            f"| {m['objective_per_sample']:.4f} |")
    if rec.get("loadavg_before") is not None:
        lines.append(f"load average (1, 5, 15 min) before: {rec['loadavg_before']}, after: "
                     f"{rec['loadavg_after']} on {os.cpu_count()} CPUs (other work skews times)")
    lines += ["", f"bank HSMM part (training['timings']['hsmm_s']): {rec['bank_hsmm_s']:.3f} s "
              f"of {rec['bank_total_s']:.3f} s; bank runs: "
              + ", ".join(f"{t:.3f}" for t in rec["bank_total_runs_s"])]
    if rec["scorer_check_max_abs_diff"] is not None:
        lines.append(f"scorer check: teleseg forward_filter vs hmmlearn score on hmmlearn's fits, "
                     f"max |diff| = {rec['scorer_check_max_abs_diff']:.2e} nats/sample")
    meth = rec["methods"]
    if "hmmlearn_log" in meth:
        ref = meth["hmmlearn_log"]["loglik_per_sample_by_letter"]
        for key in ("teleseg_hmm", "teleseg_bank"):
            mine = meth[key]["loglik_per_sample_by_letter"]
            d = {L: mine[L] - ref[L] for L in ref}
            worst = min(d, key=d.get)
            mean = float(np.mean(list(d.values())))
            lines.append(f"loglik/sample {key} - hmmlearn_log: mean {mean:+.2e}"
                         f", min {d[worst]:+.2e} ({worst}), max {max(d.values()):+.2e}")
    lines.append("")
    t = rec["targets"]
    lines.append(f"{'PASS' if t['bank_total_ok'] else 'FAIL'}: whole bank "
                 f"{rec['bank_total_s']:.3f} s <= {t['bank_total_max_s']:g} s "
                 f"[{TRAIN_BANK_S.source}]")
    if t["per_model_ok"] is None:
        lines.append("SKIP: per-model target (hmmlearn not installed)")
    else:
        ours = meth["teleseg_hmm"]["per_model_s"]
        ref = meth[t["per_model_reference"]]["per_model_s"]
        lines.append(f"{'PASS' if t['per_model_ok'] else 'FAIL'}: teleseg per-model HMM "
                     f"{ours * 1e3:.1f} ms <= hmmlearn {ref * 1e3:.1f} ms "
                     f"({t['per_model_reference']}, the faster hmmlearn implementation) "
                     f"[our goal]")
        dflt = meth["hmmlearn_log"]["per_model_s"]
        lines.append(f"info: vs hmmlearn default implementation (log) {dflt * 1e3:.1f} ms: "
                     f"{ours / dflt:.2f}x")
    return lines


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=None,
                   help=f"2Dletters folder (default ${ENV_VAR} or ../shared/data/2Dletters)")
    p.add_argument("--quick", action="store_true",
                   help="3 letters, max_iter 3, 1 repeat; never fails on targets")
    p.add_argument("--repeats", type=int, default=None, help="default 3 (1 with --quick)")
    p.add_argument("--json", type=Path, default=None, help="write the record here")
    p.add_argument("--out", type=Path, default=None,
                   help="write train_bench.md, train_bench.json and bank.tsb here")
    p.add_argument("--hmmlearn-init", choices=("teleseg", "mc"), default="teleseg",
                   help="hmmlearn's start: teleseg's time-sliced one, or its own k-means")
    a = p.parse_args(argv)
    if a.repeats is not None and a.repeats < 1:
        p.error("--repeats must be >= 1")
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    repeats = a.repeats or (1 if a.quick else 3)
    cfg = TrainConfig(max_iter=3) if a.quick else TrainConfig()
    root = a.data if a.data is not None else default_root()
    try:
        ds, data_root = load_data(root, a.quick)
    except DataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    limits = threadpoolctl.threadpool_limits(limits=1) if threadpoolctl else \
        contextlib.nullcontext()
    load_before = _loadavg()
    with limits:
        info = blas_info()
        for line in blas_lines(info):
            print(line)
        rec = run(ds, cfg, repeats, a.hmmlearn_init)
    bank = rec.pop("_bank")
    rec.update(quick=a.quick, data_root=data_root, blas=info, versions=versions(),
               loadavg_before=load_before, loadavg_after=_loadavg())
    lines = report_lines(rec)
    print("\n".join(lines))
    for path in [a.json] + ([a.out / "train_bench.json"] if a.out else []):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(rec, indent=2, default=float) + "\n")
    if a.out:
        from teleseg.cloud.bank import save_bank

        (a.out / "train_bench.md").write_text("\n".join(lines) + "\n")
        save_bank(bank, a.out / "bank.tsb")
    if a.quick:
        return 0
    t = rec["targets"]
    return 0 if t["bank_total_ok"] and t["per_model_ok"] is not False else 1


if __name__ == "__main__":
    sys.exit(main())
