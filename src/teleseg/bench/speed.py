"""``teleseg bench speed``: what the Remote, the Edge and the Cloud each cost per call.

Measured in one process, BLAS pinned to one thread:

=============================  ===========================================================
key                            meaning
=============================  ===========================================================
``online_update_us_median``    one :class:`~teleseg.recognition.LetterFilter` update of all
                               letters (µs), median over every sample of the test letters:
                               the clean sensor's recognizer as the Cloud calibrated it
                               (:func:`teleseg.recognition.calibrate.calibrate_sensors`;
                               on 2Dletters Student-t emissions, durations x1/8)
``online_update_us_p99``       its 99th percentile (µs)
``online_update_noisy_us_``    the same for the paper's noisy sensor: its calibrated
``median``                     recognizer (on 2Dletters Gaussian emissions, durations x1/2),
                               with the sensor's noise model, on noisy samples
``calibration``                the two calibrations measured (``--quick``: none, Student-t
                               3 dof for the clean sensor and Gaussian for the noisy one)
``hmmlearn_rescore_us_median`` re-scoring the prefix at 50 % length with hmmlearn: one
                               ``GaussianHMM.score`` per letter, same parameters (µs, median)
``rescore_ratio``              ``hmmlearn_rescore_us_median / online_update_us_median``
``oracle_step_us_median``      the pure reference step :func:`teleseg.models.hsmm.online_step`
                               with its log-likelihoods, at mid-letter, on the same bank (µs):
                               the baseline the filter is tested against
``synthesis_ms_median``        one 200-step synthesis, prediction (eq. 14–15) + LQT (eq. 16),
                               from the start of a letter (ms, median)
``train_bank_s``               training the whole bank (s, median of ``repeats`` runs)
``n_letters``, ``n_states``,   the bank that was measured
``max_duration``, ``data``
=============================  ===========================================================
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def _timed(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def measure(dataset, n_train: int = 8, repeats: int = 3, n_test_letters: int | None = None,
            synth_repeats: int = 200, calibrate: bool = True) -> dict:
    from ..cloud.train import TrainConfig, train_bank
    from ..data.features import features
    from ..models import hsmm
    from ..recognition import LetterFilter
    from ..recognition.calibrate import calibrate_sensors
    from ..synthesis.reference import synthesize
    from .recognition import paper_sensor

    train, test = dataset.split(n_train)
    times, bank = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        bank = train_bank(train, TrainConfig())
        times.append(time.perf_counter() - t0)
    p = bank.hsmm
    labels = bank.labels[:n_test_letters] if n_test_letters else bank.labels

    # the Remote: one update of all letters, over every sample of one test demo per letter,
    # with each sensor's recognizer as the Cloud calibrated it
    sensor = paper_sensor(bank.kinds, bank.n_dims)
    if calibrate:
        cals = calibrate_sensors(train, TrainConfig(), sensor)
    else:
        cals = {"clean": {"dof": 3.0}, "noisy": {"dof": None}}
    rng = np.random.default_rng(0)

    filters = {"clean": (LetterFilter.from_bank(bank.with_calibration(cals["clean"])), None),
               "noisy": (LetterFilter.from_bank(bank.with_calibration(cals["noisy"]), sensor),
                         sensor)}
    upd_times = {k: [] for k in filters}
    # letter by letter, the two sensors in turn (a machine that drifts in speed drifts for
    # both), after one untimed letter through each
    for n, lab in enumerate([labels[0]] + list(labels)):
        for k, (f, noise) in filters.items():
            x = features(test[lab].pos[0], test.dt, bank.kinds)
            if noise is not None:
                x = x + rng.uniform(-1.0, 1.0, x.shape) * noise.half_widths
            f.reset()
            for t in range(len(x)):
                t0 = time.perf_counter()
                f.update(x[t])
                if n > 0:
                    upd_times[k].append(time.perf_counter() - t0)
    upd, upd_noisy = np.array(upd_times["clean"]), np.array(upd_times["noisy"])
    # the same step with the pure oracle, for scale
    x = features(test[labels[0]].pos[0], test.dt, bank.kinds)
    st = hsmm.online_init(p)
    for t in range(len(x) // 2):
        st = hsmm.online_step(p, st, hsmm.log_mvn(x[t][None], p.means, p.covs)[..., 0, :])
    xt = x[len(x) // 2][None]
    oracle = _timed(lambda: hsmm.online_step(p, st, hsmm.log_mvn(xt, p.means, p.covs)[..., 0, :]),
                    200)

    # hmmlearn re-scoring the 50 % prefix under every letter
    from .baselines import hmmlearn_models

    # the HSMM's emissions with its left-to-right order and mean durations as an HMM
    stay = 1.0 - 1.0 / np.maximum(bank.durations.mean(), 1.0)  # (L, K)
    A = np.zeros(stay.shape + stay.shape[-1:])
    k = np.arange(bank.n_states)
    A[:, k, k] = stay
    A[:, k[:-1], k[1:]] = 1.0 - stay[:, :-1]
    A[:, -1, -1] = 1.0
    models = hmmlearn_models(zip(p.initial_probs, A, p.means, p.covs, strict=True))
    half = x[: len(x) // 2]
    rescore = _timed(lambda: [m.score(half) for m in models], 50)

    # the Edge: a 200-step synthesis from the start of a letter
    lab = labels[0]
    i = bank.index(lab)
    alpha = hsmm.initial_alpha(p.initial_probs[i], p.duration_pmf[i])
    x0 = test[lab].pos[0, 0]
    synth = _timed(lambda: synthesize(p[i], alpha, 200, x0, bank.dt, kinds=bank.kinds),
                   synth_repeats)
    med = float(np.median(upd) * 1e6)
    return {
        "online_update_us_median": med,
        "online_update_us_p99": float(np.percentile(upd, 99) * 1e6),
        "online_update_noisy_us_median": float(np.median(upd_noisy) * 1e6),
        "hmmlearn_rescore_us_median": float(np.median(rescore) * 1e6),
        "rescore_ratio": float(np.median(rescore) * 1e6 / med),
        "oracle_step_us_median": float(np.median(oracle) * 1e6),
        "synthesis_ms_median": float(np.median(synth) * 1e3),
        "train_bank_s": float(np.median(times)),
        "n_letters": len(bank.labels),
        "n_states": bank.n_states,
        "max_duration": bank.durations.max_duration,
        "data": dataset.name,
        "calibration": {k: {"dof": c.get("dof"), "duration_scale": c.get("duration_scale", 1.0),
                            "temperature": c.get("temperature", 1.0)} for k, c in cals.items()},
    }


TARGETS = (
    ("online_update_us_median", "<=", 100.0, "online update median <= 100 us"),
    ("online_update_noisy_us_median", "<=", 100.0,
     "online update median <= 100 us, the noisy sensor's recognizer"),
    ("online_update_us_p99", "<=", 500.0, "online update p99 <= 500 us"),
    ("rescore_ratio", ">=", 50.0, "online update >= 50x faster than hmmlearn re-scoring"),
    ("synthesis_ms_median", "<=", 2.0, "200-step synthesis <= 2 ms"),
    ("train_bank_s", "<=", 5.0, "whole bank <= 5 s"),
)


def _desc(r: dict, sensor: str) -> str:
    c = r["calibration"][sensor]
    em = "Gaussian" if c["dof"] is None else f"Student-t {c['dof']:g} dof"
    return f"{em}, durations x{c['duration_scale']:g}"


def report(r: dict) -> str:
    lines = [
        f"data {r['data']}: {r['n_letters']} letters, {r['n_states']} states, "
        f"Dmax {r['max_duration']}",
        "",
        "| what | median | p99 | baseline (same run) | ratio |",
        "|---|---:|---:|---:|---:|",
        f"| Remote: online update, all letters, clean sensor ({_desc(r, 'clean')}) | "
        f"{r['online_update_us_median']:.1f} us | "
        f"{r['online_update_us_p99']:.1f} us | hmmlearn re-score 50 %: "
        f"{r['hmmlearn_rescore_us_median']:.0f} us | {r['rescore_ratio']:.0f}x faster |",
        f"| Remote: the same, noisy sensor ({_desc(r, 'noisy')}) | "
        f"{r['online_update_noisy_us_median']:.1f} us | | | |",
        f"| Remote: pure oracle step (hsmm.online_step) | {r['oracle_step_us_median']:.1f} us | "
        f"| | filter {r['oracle_step_us_median'] / r['online_update_us_median']:.1f}x faster |",
        f"| Edge: 200-step synthesis (prediction + LQT) | {r['synthesis_ms_median']:.2f} ms | "
        f"| | |",
        f"| Cloud: train the whole bank | {r['train_bank_s']:.2f} s | | | |",
        "",
    ]
    for key, op, bound, text in TARGETS:
        ok = r[key] <= bound if op == "<=" else r[key] >= bound
        lines.append(f"{'PASS' if ok else 'FAIL'}: {text} ({r[key]:.3g})")
    return "\n".join(lines)


def main(argv=None) -> int:
    from ..data.sources import default_spec, load_dataset

    ap = argparse.ArgumentParser(prog="teleseg bench speed", description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=None, help="data spec (default: 2dletters if present)")
    ap.add_argument("--quick", action="store_true",
                    help="fewer repeats and letters, no calibration (CI)")
    ap.add_argument("--json", default=None, help="write the numbers as one JSON record")
    args = ap.parse_args(argv)
    spec = args.data or default_spec()
    ds = load_dataset(spec)
    if args.quick:
        r = measure(ds, repeats=1, n_test_letters=3, synth_repeats=20, calibrate=False)
    else:
        r = measure(ds)
    print(report(r))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(r, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
