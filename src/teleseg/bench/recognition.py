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
sequence; from the Remote's full belief over the true remaining length), the same three with
``synthesis_error_edge`` in place of ``synthesis_error`` (on the path the Edge takes: the plan it
rebuilds from the timeline it receives, over its own horizon; :mod:`.recbench.edgepath`),
``n_correct``, ``n_wrong``, ``recognition_error_ci_lo`` and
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
to one thread each, started with ``--start-method`` (default forkserver; spawn and fork work
too and give the same records).

Layout: :mod:`teleseg.bench.recbench` holds the pieces, one concern each: ``splits`` (data,
splits, the paper's sensor noise), ``methods`` (teleseg, hmmlearn, DTW as tasks), ``commits``
(the commit study), ``tempo`` (the tempo study), ``stats`` (records and bootstrap intervals),
``report`` (targets, tables, files, figures), ``runner`` (the worker pool); this module is the
command and keeps their names importable from here.
"""

# ruff: noqa: E402
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy; main() also applies threadpool_limits(1)

import contextlib
import json
import sys
import time
from pathlib import Path

from ..data.dataset import DataError
from .recbench.commits import (
    TARGET_WRONG_COMMITS,
    THRESHOLD_WINDOWS,
    THRESHOLDS,
    WINDOWS,
    best_rule,
    commit_points,
    commit_records,
    commit_rules,
)
from .recbench.context import Context, init_worker
from .recbench.methods import (
    DTW_STRIDE,
    METHODS,
    QUICK_DTW_STRIDE,
    SYNTH_DRAWS,
    Chunk,
    dtw_check,
    dtw_prefix_costs,
    hmmlearn_prefix_loglik,
)
from .recbench.random_splits import (
    N_RANDOM_SPLITS,
    QUICK_RANDOM_SPLITS,
    can_split,
    random_split,
    random_splits,
    split_records,
    union,
)
from .recbench.report import (
    SCHEMA,
    TARGET_MEDIAN_COMMIT_PCT,
    TARGET_NOISY,
    TARGET_SYNTH,
    commit_csv_path,
    evaluate_targets,
    public,
    report_lines,
    write_csv,
    write_figures,
)
from .recbench.runner import FRACTIONS, QUICK_FRACTIONS, START_METHOD, calibrations_ahead, run
from .recbench.splits import (
    CONDITIONS,
    N_DRAWS,
    N_TRAIN,
    NOISE_HALF_WIDTH,
    QUICK_LETTERS,
    SPLITS,
    TestSet,
    default_data_root,
    load_data,
    make_test_set,
    paper_sensor,
    prefix_lengths,
)
from .recbench.stats import N_BOOTSTRAP, _paired_interval, bootstrap_ci, length_records
from .recbench.tempo import QUICK_TEMPOS, TEMPO_FRACTIONS, TEMPOS, tempo_lines

__all__ = [
    "N_RANDOM_SPLITS", "QUICK_RANDOM_SPLITS", "can_split", "random_split", "random_splits",
    "split_records", "union", "CONDITIONS", "Chunk", "Context", "DTW_STRIDE", "FRACTIONS",
    "METHODS", "N_BOOTSTRAP",
    "N_DRAWS", "N_TRAIN", "NOISE_HALF_WIDTH", "QUICK_DTW_STRIDE", "QUICK_FRACTIONS",
    "QUICK_LETTERS", "QUICK_TEMPOS", "SCHEMA", "SPLITS", "START_METHOD", "SYNTH_DRAWS",
    "TARGET_MEDIAN_COMMIT_PCT", "TARGET_NOISY", "TARGET_SYNTH", "TARGET_WRONG_COMMITS",
    "TEMPOS", "TEMPO_FRACTIONS", "THRESHOLDS", "THRESHOLD_WINDOWS", "TestSet", "WINDOWS",
    "_paired_interval", "best_rule", "bootstrap_ci", "commit_csv_path", "commit_points",
    "commit_records", "commit_rules", "default_data_root", "dtw_check", "dtw_prefix_costs",
    "evaluate_targets", "hmmlearn_prefix_loglik", "init_worker", "length_records",
    "load_data", "main", "make_test_set", "paper_sensor", "prefix_lengths", "public",
    "report_lines", "run", "tempo_lines", "write_csv", "write_figures",
]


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
    p.add_argument("--random-splits", type=checks.nonnegative_int, default=None,
                   metavar="N", help=f"seeded random splits beside the paper's "
                                     f"({N_RANDOM_SPLITS}; {QUICK_RANDOM_SPLITS} with --quick; "
                                     f"not with --train/--test)")
    p.add_argument("--start-method", choices=("forkserver", "spawn", "fork"),
                   default=START_METHOD,
                   help=f"how the worker processes start ({START_METHOD}); the same records")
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
    from ..pool import preload

    preload("teleseg.bench.warm")  # its workers synthesize too
    with limits:
        n_random = (QUICK_RANDOM_SPLITS if a.quick else N_RANDOM_SPLITS) \
            if a.random_splits is None else a.random_splits
        full = union(train, tests["heldout"]) if a.train is None else None
        splitting = full is not None and n_random and can_split(full)
        # every split's calibration queued at once (jobs > 1): the next ones run while this
        # process evaluates the first
        splits = [random_split(full, N_TRAIN, a.seed, i) for i in range(n_random)] \
            if splitting else []
        ahead = None if jobs <= 1 else calibrations_ahead(
            [train] + [tr for tr, _ in splits], jobs, a.seed)
        try:
            res = run(train, tests, a.quick, a.seed, jobs, a.synth_draws,
                      start_method=a.start_method, calibrations=ahead and ahead[0])
            if splitting:
                recs, rmeta = random_splits(splits, a.quick, a.seed, jobs, a.start_method,
                                            calibrations=ahead and ahead[1:])
                res["records"] += recs
                res["meta"]["random_splits"] = rmeta
            elif n_random:
                why = ("your own --train/--test split" if a.train is not None
                       else "too few demonstrations per letter")
                print(f"note: no random splits ({why})", file=sys.stderr)
        except DataError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        finally:
            for f in ahead or ():
                f.cancel()  # those not started (after an error)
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


main = __import__(f"{__package__}.writers", fromlist=["_"]).recognition_hook(main)


if __name__ == "__main__":
    sys.exit(main())
