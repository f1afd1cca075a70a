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
                               the speed baseline (the exactness oracles are
                               :func:`teleseg.models.hsmm.log_forward_filter` and brute force)
``oracle_ratio``,              the pure step's median over the update's median, clean and
``oracle_ratio_noisy``         noisy sensor, in the thread's CPU time (``cpu_us``), measured in
                               the same run (machines differ); ``oracle_ratio_wall``: the same
                               from the wall clock, which on a shared machine also counts
                               other processes
``engine``                     the recognition engine measured (numba, else numpy)
``letters_us``                 one update of synthetic banks of 26, 260 and 2,600 letters
                               (the bank's letters repeated, means shifted), clean sensor's
                               recognizer, µs (median); ``letters_linearity``: the per-letter
                               cost at 2,600 over that at 26
``sessions_us_per_update``     ``n_sessions`` operators updated in one call per tick (each
                               session at its own place in its own letter, resets on their
                               own), µs per operator-update (median over ticks, wall clock;
                               ``sessions.cpu_us_per_update``: the thread's CPU time), and
                               ``sessions_at_60hz``: operators one core serves at 60 Hz, from
                               the CPU time (on a shared machine the wall clock also counts
                               other processes; ``sessions.at_60hz_wall`` from it)
``numpy_update_us_median``     the numpy engine's update (same numbers, the fallback)
``jit``                        numba: a new filter and its first updates in a new process
                               with an empty cache (``cold_s``: compiling) and with the cache
                               it left (``warm_s``),
                               and the installed size of numba + llvmlite (``install_mb``)
``synthesis_ms_median``        one 200-step synthesis, prediction (eq. 14–15) + LQT (eq. 16),
                               from the start of a letter (ms, median)
``train_bank_s``               training the whole bank (s, median of ``repeats`` runs)
``calibrate_s``                calibrating the clean sensor's recognizer, as ``teleseg train``
                               does (s; null with ``--quick``)
``train_command_s``            ``teleseg train`` on the data, in a new process (s; null with
                               ``--quick``)
``n_letters``, ``n_states``,   the bank that was measured
``max_duration``, ``data``
=============================  ===========================================================
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from .targets import SPEED, exit_status  # noqa: E402


def _timed(fn, n: int, cpu: list | None = None) -> np.ndarray:
    """Wall seconds of ``n`` calls (and the thread's CPU seconds of each into ``cpu``)."""
    out = np.empty(n)
    for i in range(n):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        out[i] = time.perf_counter() - t0
        if cpu is not None:
            cpu.append(time.thread_time() - c0)
    return out


def tiled_hsmm(p, n_letters: int, seed: int = 0):
    """A synthetic bank of ``n_letters`` motions: the letters of ``p`` repeated, each copy's
    means shifted a little (so that no two letters are the same)."""
    from ..models.hsmm import HSMMParams

    L = p.means.shape[0]
    idx = np.arange(n_letters) % L
    shift = np.random.default_rng(seed).normal(scale=0.5, size=(n_letters, 1, p.means.shape[-1]))
    shift[:L] = 0.0  # the first copy is the bank itself
    return HSMMParams(p.initial_probs[idx], p.transition_matrix[idx], p.means[idx] + shift,
                      p.covs[idx], p.duration_pmf[idx])


def _letter_updates(f, xs, noise=None, rng=None, skip_first: bool = True,
                    cpu: list | None = None) -> np.ndarray:
    """Seconds per update, every sample of every sequence in ``xs`` (the first untimed); the
    thread's CPU seconds of each into ``cpu``."""
    out = []
    for n, x in enumerate(([xs[0]] if skip_first else []) + list(xs)):
        if noise is not None:
            x = x + rng.uniform(-1.0, 1.0, x.shape) * noise.half_widths
        f.reset()
        for t in range(len(x)):
            t0, c0 = time.perf_counter(), time.thread_time()
            f.update(x[t])
            dt = time.perf_counter() - t0
            if n > 0 or not skip_first:
                out.append(dt)
                if cpu is not None:
                    cpu.append(time.thread_time() - c0)
    return np.array(out)


def measure_letters(params, xs, sizes=(26, 260, 2600), temperature=1.0, dof=np.inf,
                    max_samples: int = 60) -> dict:
    """One update against the number of letters (synthetic banks, see :func:`tiled_hsmm`)."""
    from ..recognition import LetterFilter

    out = {}
    for n in sizes:
        f = LetterFilter(tiled_hsmm(params, n), temperature=temperature, dof=dof)
        x = xs[0][:max_samples]
        f.update(x[0])  # compiled, and the first sample's special step
        f.reset()
        times = []
        for t in range(len(x)):
            t0 = time.perf_counter()
            f.update(x[t])
            times.append(time.perf_counter() - t0)
        out[str(n)] = float(np.median(times) * 1e6)
    return out


def measure_sessions(params, xs, n_sessions: int = 1000, n_ticks: int = 60,
                     temperature=1.0, dof=np.inf, seed: int = 0) -> dict:
    """Many operators, one call per tick: every session draws its own letter from its own
    point in it; a session whose letter ends starts the next one (``reset(sessions)``)."""
    from ..recognition import LetterFilter

    rng = np.random.default_rng(seed)
    f = LetterFilter(params, batch_shape=(n_sessions,), temperature=temperature, dof=dof)
    which = rng.integers(len(xs), size=n_sessions)
    pos = rng.integers(0, min(len(x) for x in xs) // 2, size=n_sessions)
    D = xs[0].shape[-1]
    times, cpu = [], []
    for tick in range(n_ticks + 5):
        x = np.empty((n_sessions, D))
        done = []
        for s in range(n_sessions):
            seq = xs[which[s]]
            if pos[s] >= len(seq):
                done.append(s)
                which[s] = rng.integers(len(xs))
                pos[s] = 0
                seq = xs[which[s]]
            x[s] = seq[pos[s]]
            pos[s] += 1
        if done:
            f.reset(done)
        t0, c0 = time.perf_counter(), time.thread_time()
        f.update(x)
        if tick >= 5:  # the first ticks compile and start every letter
            times.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
    per = float(np.median(times) / n_sessions * 1e6)
    per_cpu = float(np.median(cpu) / n_sessions * 1e6)
    # "on one core": the time this thread ran, not the wall clock, which on a shared machine
    # also counts the other processes' time slices (both are reported)
    return {"n_sessions": n_sessions, "us_per_update": per, "cpu_us_per_update": per_cpu,
            "at_60hz": int(1e6 / (60.0 * per_cpu)), "at_60hz_wall": int(1e6 / (60.0 * per))}


def measure_jit() -> dict:
    """numba's start-up: the first update of a new process with an empty cache (compiling)
    and with the cache that left (loading), and what numba + llvmlite take on disk."""
    import subprocess
    import tempfile

    from ..recognition.engine import numba_available

    if not numba_available():
        return {"available": False}
    import llvmlite
    import numba

    def size_mb(mod) -> float:
        root = os.path.dirname(mod.__file__)
        total = 0
        for d, _, files in os.walk(root):
            total += sum(os.path.getsize(os.path.join(d, f)) for f in files)
        return total / 1e6

    code = ("import time, numpy as np\n"
            "t0 = time.perf_counter()\n"
            "from teleseg.data.generator import generate_dataset\n"
            "from teleseg.cloud.train import TrainConfig, train_bank\n"
            "from teleseg.recognition import LetterFilter\n"
            "b = train_bank(generate_dataset(letters='AB', n_demos=3, n_samples=60, seed=0),"
            " TrainConfig(n_states=3, max_iter=2))\n"
            "t1 = time.perf_counter()\n"  # the filter compiles (or loads) its kernel
            "f = LetterFilter(b.hsmm, dof=3.0)\n"
            "f.update(np.zeros(b.n_features)); f.update(np.zeros(b.n_features))\n"
            "print(time.perf_counter() - t1)\n")
    out = {"available": True, "install_mb": round(size_mb(numba) + size_mb(llvmlite), 1)}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, TELESEG_ENGINE="numba")
        for key in ("cold_s", "warm_s"):
            r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                               text=True, check=True)
            out[key] = float(r.stdout.strip().splitlines()[-1])
    return out


def time_train_command(spec: str, n_train: int = 8) -> float:
    """Wall time of ``teleseg train --data spec --n-train n_train`` in a new process, as a user
    runs it: start-up, loading, training and calibration, writing the bank (s)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "teleseg.cli.main", "train", "--data", spec,
                        "--n-train", str(n_train), "--out", f"{tmp}/bank.tsb"], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t0


def measure(dataset, n_train: int = 8, repeats: int = 3, n_test_letters: int | None = None,
            synth_repeats: int = 200, calibrate: bool = True, letter_sizes=(26, 260, 2600),
            n_sessions: int = 1000, n_ticks: int = 60, jit: bool = True,
            train_command_spec: str | None = None) -> dict:
    from ..cloud.train import TrainConfig, train_bank
    from ..data.features import features
    from ..models import hsmm
    from ..recognition import LetterFilter
    from ..recognition.calibrate import calibrate_temperature
    from ..recognition.engine import default_engine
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
    xs = [features(test[lab].pos[0], test.dt, bank.kinds) for lab in labels]

    # the Remote: one update of all letters, over every sample of one test demo per letter,
    # with each sensor's recognizer as the Cloud calibrated it
    sensor = paper_sensor(bank.kinds, bank.n_dims)
    calibrate_s = None
    if calibrate:  # as calibrate_sensors does, one after the other: the clean one timed
        t0 = time.perf_counter()
        cals = {"clean": calibrate_temperature(train, TrainConfig())}
        calibrate_s = time.perf_counter() - t0
        cals["noisy"] = calibrate_temperature(train, TrainConfig(), noise=sensor, rng_seed=0)
    else:
        cals = {"clean": {"dof": 3.0}, "noisy": {"dof": None}}
    rng = np.random.default_rng(0)
    clean = bank.with_calibration(cals["clean"])
    filters = {"clean": (LetterFilter.from_bank(clean), None),
               "noisy": (LetterFilter.from_bank(bank.with_calibration(cals["noisy"]), sensor),
                         sensor)}
    upd_times = {k: [] for k in filters}
    upd_cpu = {k: [] for k in filters}
    # letter by letter, the two sensors in turn (a machine that drifts in speed drifts for
    # both), after one untimed letter through each
    for n, x in enumerate([xs[0]] + xs):
        for k, (f, noise) in filters.items():
            cpu = []
            u = _letter_updates(f, [x], noise, rng, skip_first=False, cpu=cpu)
            if n > 0:
                upd_times[k].extend(u)
                upd_cpu[k].extend(cpu)
    upd, upd_noisy = np.array(upd_times["clean"]), np.array(upd_times["noisy"])
    # the same step with the pure oracle, for scale
    x = xs[0]
    st = hsmm.online_init(p)
    for t in range(len(x) // 2):
        st = hsmm.online_step(p, st, hsmm.log_mvn(x[t][None], p.means, p.covs)[..., 0, :])
    xt = x[len(x) // 2][None]
    oracle_cpu = []
    oracle = _timed(lambda: hsmm.online_step(p, st, hsmm.log_mvn(xt, p.means, p.covs)[..., 0, :]),
                    200, oracle_cpu)
    # the numpy engine (the fallback without numba), a few letters
    fnp = LetterFilter.from_bank(clean, engine="numpy")
    upd_np = _letter_updates(fnp, xs[:2])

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

    # scale: letters and sessions, with the clean sensor's recognizer
    cp = clean.recognition_hsmm()
    letters = measure_letters(cp, xs, letter_sizes, clean.temperature, clean.dof)
    sessions = measure_sessions(cp, xs, n_sessions, n_ticks, clean.temperature, clean.dof)
    med = float(np.median(upd) * 1e6)
    med_noisy = float(np.median(upd_noisy) * 1e6)
    oracle_us = float(np.median(oracle) * 1e6)
    # the ratios from the thread's CPU time: on a shared machine the wall clock also counts
    # other processes' time slices, differently for the two (measured one after the other)
    cpu_us = {k: float(np.median(v) * 1e6) for k, v in upd_cpu.items()}
    oracle_cpu_us = float(np.median(oracle_cpu) * 1e6)
    sizes = sorted(int(n) for n in letters)
    return {
        "engine": default_engine(),
        "online_update_us_median": med,
        "online_update_us_p99": float(np.percentile(upd, 99) * 1e6),
        "online_update_noisy_us_median": med_noisy,
        "numpy_update_us_median": float(np.median(upd_np) * 1e6),
        "hmmlearn_rescore_us_median": float(np.median(rescore) * 1e6),
        "rescore_ratio": float(np.median(rescore) * 1e6 / med),
        "oracle_step_us_median": oracle_us,
        "oracle_ratio": oracle_cpu_us / cpu_us["clean"],
        "oracle_ratio_noisy": oracle_cpu_us / cpu_us["noisy"],
        "cpu_us": {"online_update": cpu_us["clean"], "online_update_noisy": cpu_us["noisy"],
                   "oracle_step": oracle_cpu_us},
        "oracle_ratio_wall": oracle_us / med,
        "oracle_ratio_noisy_wall": oracle_us / med_noisy,
        "letters_us": letters,
        "letters_us_260": letters.get("260", float("nan")),
        "letters_linearity": (letters[str(sizes[-1])] / sizes[-1]) / (letters[str(sizes[0])]
                                                                       / sizes[0]),
        "sessions": sessions,
        "sessions_us_per_update": sessions["us_per_update"],
        "sessions_at_60hz": sessions["at_60hz"],
        "jit": measure_jit() if jit else {"available": None},
        "synthesis_ms_median": float(np.median(synth) * 1e3),
        "train_bank_s": float(np.median(times)),
        "calibrate_s": calibrate_s,
        "train_command_s": None if train_command_spec is None else
        time_train_command(train_command_spec, n_train),
        "n_letters": len(bank.labels),
        "n_states": bank.n_states,
        "max_duration": bank.durations.max_duration,
        "data": dataset.name,
        "calibration": {k: {"dof": c.get("dof"), "duration_scale": c.get("duration_scale", 1.0),
                            "temperature": c.get("temperature", 1.0)} for k, c in cals.items()},
    }


TARGETS = SPEED  # every target once, with its source: teleseg.bench.targets


def failed_targets(r: dict) -> list[str]:
    """The targets ``r`` misses (their texts)."""
    return [t.text for t in TARGETS if not t.passed(r[t.key])]


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _cpu(r: dict, key: str) -> str:
    v = (r.get("cpu_us") or {}).get(key)
    return "-" if v is None else f"{v:.1f}"


def _desc(r: dict, sensor: str) -> str:
    c = r["calibration"][sensor]
    em = "Gaussian" if c["dof"] is None else f"Student-t {c['dof']:g} dof"
    return f"{em}, durations x{c['duration_scale']:g}"


def report(r: dict) -> str:
    jit = r.get("jit") or {}
    lines = [
        f"data {r['data']}: {r['n_letters']} letters, {r['n_states']} states, "
        f"Dmax {r['max_duration']}; engine {r['engine']}",
        "",
        "| what | median | p99 | baseline (same run) | ratio |",
        "|---|---:|---:|---:|---:|",
        f"| Remote: online update, all letters, clean sensor ({_desc(r, 'clean')}) | "
        f"{r['online_update_us_median']:.1f} us | "
        f"{r['online_update_us_p99']:.1f} us | hmmlearn re-score 50 %: "
        f"{r['hmmlearn_rescore_us_median']:.0f} us | {r['rescore_ratio']:.0f}x faster |",
        f"| Remote: the same, noisy sensor ({_desc(r, 'noisy')}) | "
        f"{r['online_update_noisy_us_median']:.1f} us | | pure step: "
        f"{r['oracle_step_us_median']:.0f} us | {r['oracle_ratio_noisy']:.1f}x faster |",
        f"| Remote: pure reference step (hsmm.online_step) | {r['oracle_step_us_median']:.1f} us "
        f"| | | filter {r['oracle_ratio']:.1f}x faster |",
        f"| Remote: CPU time (the ratios' source), update clean / noisy, pure step | "
        f"{_cpu(r, 'online_update')} / {_cpu(r, 'online_update_noisy')} / "
        f"{_cpu(r, 'oracle_step')} us | | | wall-clock ratios "
        f"{r.get('oracle_ratio_wall', float('nan')):.1f}x / "
        f"{r.get('oracle_ratio_noisy_wall', float('nan')):.1f}x |",
        f"| Remote: numpy engine (the fallback), clean sensor | "
        f"{r['numpy_update_us_median']:.1f} us | | | |",
    ]
    for n, us in r["letters_us"].items():
        lines.append(f"| Remote: one update, synthetic bank of {n} letters | {us:.1f} us | | | "
                     f"{us / int(n):.2f} us per letter |")
    s = r["sessions"]
    lines += [
        f"| Cloud/Remote: {s['n_sessions']} sessions in one call per tick | "
        f"{s['us_per_update']:.2f} us per operator-update (wall; CPU "
        f"{s.get('cpu_us_per_update', float('nan')):.2f} us) | | | {s['at_60hz']} operators "
        f"at 60 Hz on one core (wall clock: {s.get('at_60hz_wall', '-')}) |",
        f"| Edge: 200-step synthesis (prediction + LQT) | {r['synthesis_ms_median']:.2f} ms | "
        f"| | |",
        f"| Cloud: train the whole bank | {r['train_bank_s']:.2f} s | | | |",
        f"| Cloud: calibrate the recognizer (clean sensor, 2-fold CV) | "
        f"{_fmt(r.get('calibrate_s'), '.1f')} s | | | |",
        f"| `teleseg train` (a new process: start-up, training, calibration) | "
        f"{_fmt(r.get('train_command_s'), '.1f')} s | | | |",
        "",
    ]
    if jit.get("available"):
        lines += [f"numba: {jit['install_mb']:.0f} MB installed (numba + llvmlite); first update "
                  f"of a new process {jit['cold_s']:.1f} s compiling (empty cache), "
                  f"{jit['warm_s']:.2f} s from the cache", ""]
    for t in TARGETS:
        lines.append(t.line(r[t.key]))
    return "\n".join(lines)


def main(argv=None) -> int:
    from ..cli import checks
    from ..data.sources import default_spec, load_dataset

    ap = checks.Parser(prog="teleseg bench speed", description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=checks.data_spec, default=None,
                    help="data spec (default: 2dletters if present)")
    ap.add_argument("--quick", action="store_true",
                    help="fewer repeats and letters, no calibration (CI)")
    ap.add_argument("--json", type=checks.writable_file, default=None,
                    help="write the numbers as one JSON record")
    args = ap.parse_args(argv)
    spec = args.data or default_spec()
    ds = load_dataset(spec)
    if args.quick:
        r = measure(ds, repeats=1, n_test_letters=3, synth_repeats=20, calibrate=False,
                    letter_sizes=(26, 52), n_sessions=20, n_ticks=5, jit=False)
    else:
        r = measure(ds, train_command_spec=spec)
    print(report(r))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(r, fh, indent=2)
    return exit_code(r, args.quick)


def exit_code(r: dict, quick: bool) -> int:
    """1 when a full run misses a target; ``--quick`` (CI) never fails on them."""
    return exit_status([t.passed(r[t.key]) for t in TARGETS], quick)


if __name__ == "__main__":
    sys.exit(main())
