"""``teleseg``: train, inspect and plot the model bank; fetch data; run the demo.

Every sub-command is one function ``cmd_<name>(args) -> int``; errors the user can fix
(bad data, a damaged bank) are printed as one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..cloud.bank import Bank, BankError, load_bank, save_bank
from ..data.dataset import DataError
from . import checks
from .checks import ArgError


def _train_config(args):
    from ..cloud.train import TrainConfig

    return TrainConfig(n_states=args.n_states, max_iter=args.max_iter, reg=args.reg,
                       duration_kind=args.duration_kind,
                       kinds=tuple(args.features))


def _tempos(text: str) -> tuple[float, ...]:
    from ..recognition.calibrate import check_tempos

    try:
        return check_tempos(float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a list of speeds: {text!r} ({exc})") from None


def _add_train_options(p):
    p.add_argument("--n-states", type=checks.positive_int, default=10,
                   help="HSMM states per letter (10)")
    p.add_argument("--max-iter", type=checks.positive_int, default=50,
                   help="EM iteration cap (50)")
    p.add_argument("--reg", type=checks.positive_float, default=1e-2,
                   help="covariance regularization relative to data variance (1e-2)")
    p.add_argument("--duration-kind", choices=("gaussian", "lognormal"), default="gaussian")
    p.add_argument("--features", type=checks.features, default=("pos", "vel"),
                   help="features of eq. 1 (pos,vel)")
    p.add_argument("--n-train", type=checks.positive_int, default=None,
                   help="train on the first N demonstrations of each label (the paper: 8)")
    p.add_argument("--dt", type=checks.positive_float, default=None,
                   help="time step in s (default: the data's; the paper's timing is 1/60)")
    p.add_argument("--no-calibrate", action="store_true",
                   help="skip the cross-validated calibration of the recognizer (temperature, "
                        "emission tails, duration spreads)")
    p.add_argument("--calibration-tempos", type=_tempos, default=(1.0,), metavar="S,S,..",
                   help="calibrate for operators drawing at these speeds relative to the "
                        "demonstrations, e.g. 0.9,1,1.1 (default 1: their own speed)")


def _load_training_data(spec: str, n_train: int | None, dt: float | None):
    from ..data.sources import load_dataset

    ds = load_dataset(spec, dt=dt)
    if n_train is not None:
        ds = ds.split(n_train)[0]
    return ds


def bank_summary(bank: Bank) -> str:
    """The ``teleseg inspect`` table."""
    tr = bank.training
    cfg = tr["config"]
    n_samples = bank.data["n_samples"]
    lines = [
        f"bank       {len(bank.labels)} labels, {bank.n_states} states, Dmax "
        f"{bank.durations.max_duration} samples, features {'+'.join(bank.kinds)}, "
        f"dt {bank.dt:g} s",
        f"data       {bank.data['name']} (fingerprint {bank.data['fingerprint'][:16]})",
        f"training   reg {cfg['reg']:g}, max_iter {cfg['max_iter']}, durations "
        f"{bank.durations.kind}; {tr['timings']['total_s']:.2f} s",
        f"recognizer {bank.recognizer_summary()}"
        + ("" if bank.calibration else " (not calibrated)"),
        f"hash       {bank.content_hash}",
        "",
        "| label | demos | EM iter | conv | loglik/sample first -> last | mean state durations (s)"
        " | segments (steps) |",
        "|---|---|---|---|---|---|---|",
    ]
    means = bank.durations.mean()
    for i, L in enumerate(bank.labels):
        h = tr["history"][L]
        n = bank.data["n_demos"][L] * n_samples
        durs = " ".join(f"{d * bank.dt:.2f}" for d in means[i])
        seg = bank.segments[L]
        lines.append(f"| {L} | {bank.data['n_demos'][L]} | {tr['n_iter'][L]} | "
                     f"{'yes' if tr['converged'][L] else 'no'} | {h[0] / n:.3f} -> "
                     f"{h[-1] / n:.3f} | {durs} | {seg.n_segments}: "
                     f"{' '.join(str(int(d)) for d in seg.durations)} |")
    return "\n".join(lines)


def cmd_train(args) -> int:
    from ..cloud.train import train_bank
    from .progress import Progress

    if not args.no_calibrate:  # its worker processes' imports meanwhile
        from ..pool import start_forkserver

        start_forkserver()
    ds = _load_training_data(args.data, args.n_train, args.dt)
    print(f"training on {ds.name}: {len(ds)} labels, "
          f"{sum(ds[L].n_demos for L in ds)} demonstrations, dt {ds.dt:g} s", file=sys.stderr)
    bar = Progress()
    config = _train_config(args)
    beside = None
    if not args.no_calibrate:  # the calibration in two more processes meanwhile
        from ..recognition.calibrate import calibrate_beside

        beside = calibrate_beside(ds, config, tempos=args.calibration_tempos)
    bank = train_bank(ds, config, progress=bar)
    bar.close()
    bank.data["spec"] = args.data
    # the motion tree of shared beginnings (teleseg.cloud.tree), from the models alone: built
    # while the calibration runs
    bank = bank.with_tree()
    if not args.no_calibrate:
        bank = _calibrated(bank, ds, config, args.calibration_tempos, beside)
    digest = save_bank(bank, args.out)
    print(bank_summary(bank))
    print(f"\nwrote {args.out} (sha256 {digest})")
    return 0


def _calibrated(bank, ds, config, tempos=(1.0,), beside=None):
    """``bank`` with the calibration started ``beside`` its training
    (:func:`~teleseg.recognition.calibrate.calibrate_beside`), or computed here (None, or
    when a worker process of ``beside`` died)."""
    from concurrent.futures.process import BrokenProcessPool

    from ..recognition.calibrate import CalibrationError, timed_calibration

    try:
        try:
            cal, took = beside() if beside is not None else \
                timed_calibration(ds, config, tempos=tempos)
        except BrokenProcessPool:
            print("  calibrate  a worker process of the calibration ended abruptly: "
                  "calibrating in this process", file=sys.stderr)
            cal, took = timed_calibration(ds, config, tempos=tempos)
    except CalibrationError as exc:
        print(f"calibration skipped: {exc}", file=sys.stderr)
        return bank
    summary = bank.with_calibration(cal).recognizer_summary()
    print(f"  calibrate  {summary} (2-fold cross-validation, {took:.1f} s)", file=sys.stderr)
    if cal["duration_scale"] < 1.0 and tuple(cal["tempos"]) == (1.0,):
        print("  note       the sharpened durations assume operators who draw at the "
              "demonstrations' speed; for others, train with --calibration-tempos 0.9,1,1.1",
              file=sys.stderr)
    return bank.with_calibration(cal)


def cmd_inspect(args) -> int:
    print(bank_summary(load_bank(args.bank)))
    return 0


def _figures(bank: Bank, spec: str | None, n_train: int | None, out: Path,
             letters) -> list[Path]:
    from ..viz.figures import write_figures

    spec = spec or bank.data.get("spec")
    if spec is None:
        raise DataError("the bank does not say which data it was trained on: pass --data")
    ds = _load_training_data(spec, n_train, bank.dt)
    if ds.fingerprint() != bank.data["fingerprint"]:
        print(f"note: data {spec!r} is not the bank's training data (fingerprint differs); "
              f"drawing it anyway", file=sys.stderr)
    return write_figures(bank, ds, out, letters=letters)


def cmd_plot(args) -> int:
    bank = load_bank(args.bank)
    if args.letters is not None:
        checks.check_letters(args.letters, bank.labels, f"the bank {args.bank}")
    paths = _figures(bank, args.data, args.n_train, Path(args.out),
                     None if args.letters is None else tuple(args.letters))
    for p in paths:
        print(p)
    return 0


def cmd_data(args) -> int:
    from ..data import fetch

    if args.action == "fetch":
        def progress(name, status):
            print(f"  {name}: {status}", file=sys.stderr)

        dest = fetch.fetch_2dletters(args.dest, base_url=args.base_url, progress=progress)
        print(f"2Dletters ready in {dest}")
        return 0
    status = fetch.verify_2dletters(args.dest)
    for name, s in status.items():
        print(f"{name} {s}")
    bad = [n for n, s in status.items() if s != "ok"]
    if bad:
        print(f"{len(bad)} file(s) not ok: run `teleseg data fetch`", file=sys.stderr)
        return 1
    return 0


def train_demo_bank(spec: str | None, n_train: int, out: Path, file=None, letters=None):
    """The demo's bank: trained on ``spec`` (default: 2Dletters where present, else the
    embedded generator) at 60 Hz on the first ``n_train`` demonstrations of each letter,
    calibrated, written to ``out/bank.tsb``; returns it and the held-out demonstrations.
    Progress lines go to ``file`` (default stdout). ``letters``, when given, are checked
    against the data's labels before training (an :class:`ArgError` names those missing)."""
    from ..cloud.train import TrainConfig, train_bank
    from ..data.sources import default_spec, load_dataset

    spec = spec or default_spec()
    ds = load_dataset(spec, dt=1.0 / 60.0)  # the paper's timing: samples at 60 Hz
    train, test = ds.split(n_train)
    if letters is not None:
        checks.check_letters(letters, ds.labels, f"the data {spec!r}")
    print(f"Cloud: training the model bank on {ds.name} ({len(ds)} letters, {n_train} "
          f"demonstrations each, 60 Hz)", file=file)
    config = TrainConfig()
    bank = train_bank(train, config)
    bank.data["spec"] = spec
    bank = _calibrated(bank, train, config).with_tree()
    digest = save_bank(bank, out / "bank.tsb")
    print(f"  {len(bank.labels)} letters, {bank.n_states} states, recognizer "
          f"{bank.recognizer_summary()}; wrote {out / 'bank.tsb'} (sha256 {digest[:16]})",
          file=file)
    return bank, test


def cmd_demo(args) -> int:
    """A teleoperation session in the simulator (the live system's reproducible twin): the
    Cloud trains, then a few held-out letters are drawn over a jittery link with direct
    teleoperation and Protocols I-III."""
    from ..sim.teleop import SessionConfig, run_session

    out = Path(args.out)
    bank, test = train_demo_bank(args.data, args.n_train, out, letters=args.letters)
    letters = list(args.letters)
    plant = _plant(args.plant)
    print(f"\nSession: operator draws held-out letters {' '.join(letters)}; link "
          f"{args.scenario} both ways; Edge at {1 / plant.dt:.0f} Hz on the {args.plant}; "
          f"speed-up {args.speedup:g}x\n")
    from ..recognition import calibrated_rule

    print("Protocols II and III commit with the calibrated rule (tempered posterior >= 0.99 "
          "for 10 samples).\n")
    print(TABLE_HEAD)
    traces = {}
    for L in letters:
        for proto in ("direct", "I", "II", "III"):
            kw = {"rule": calibrated_rule()} if proto in ("II", "III") else {}
            if args.scales is not None:
                kw["scales"] = args.scales
            r = run_session(bank, test[L].pos[0], L, _plant(args.plant),
                            SessionConfig(protocol=proto, scenario=args.scenario, seed=7,
                                          speedup=args.speedup, remote_kw=kw),
                            keep_trace=True)
            traces[(L, proto)] = r.trace
            print(table_row(r.record()))
    fig = _demo_figure(traces, letters, out / "teleop_paths.png", args.scenario)
    print(f"\nwrote {fig}")
    return 0


TABLE_HEAD = ("| letter | protocol | lag s | hidden s | spatial err cm | peak err cm | executed "
              "| violations |\n|---|---|---:|---:|---:|---:|---|---:|")


def table_row(r: dict) -> str:
    """One row of the session table, from a session record (SessionResult.record(), live or
    simulated)."""
    if "completion_lag_s" not in r:  # a live stroke that never ran to a report
        return (f"| {r['letter']} | {r['protocol']} | - | - | - | - | ({r.get('how')}) "
                f"| - |")
    lag = "-" if r["completion_lag_s"] is None else f"{r['completion_lag_s']:+.2f}"
    hid = "-" if r["hidden_latency_s"] is None else f"{r['hidden_latency_s']:.2f}"
    return (f"| {r['letter']} | {r['protocol']} | {lag} | {hid} | {r['spatial_error_cm']:.2f} "
            f"| {r['peak_error_cm']:.2f} | {_executed(r)} | {r['limit_violations']} |")


def _executed(r: dict) -> str:
    executed, final = r["executed_letter"], r["final_letter"]
    if executed is None:
        return "(followed)"
    if final is None:  # Protocol I replays segments, it never commits a letter
        return f"{executed} (segments)"
    if final != executed:
        return f"{executed} -> {final} (revised)"
    return executed


def _plant(kind: str):
    from ..plants import make_plant

    return make_plant(kind, 250.0)


def _demo_figure(traces, letters, path: Path, scenario: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    protos = ("direct", "I", "II", "III")
    fig = Figure(figsize=(3.0 * len(protos), 3.0 * len(letters)))
    axes = fig.subplots(len(letters), len(protos), squeeze=False)
    for i, L in enumerate(letters):
        for j, proto in enumerate(protos):
            tr = traces[(L, proto)]
            ax = axes[i][j]
            ax.plot(*tr["operator"].T, color="0.7", lw=4, label="operator")
            plan = tr["mode"] == "plan"
            p = tr["pos"]
            ax.plot(*p.T, color="tab:blue", lw=1.0, label="robot")
            ax.plot(*np.where(plan[:, None], p, np.nan).T, color="tab:red", lw=1.4,
                    label="robot, autonomous")
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(proto)
            if j == 0:
                ax.set_ylabel(L, rotation=0, fontsize=14, labelpad=12)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"operator (grey) and robot paths over {scenario}; red: synthesized or "
                 f"replayed locally at the Edge")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


BENCHES = {
    "speed": "teleseg.bench.speed",
    "recognition": "teleseg.bench.recognition",
    "latency": "teleseg.bench.latency",
    "fuzz": "teleseg.bench.fuzz",
    "faults": "teleseg.bench.faults",
    "live": "teleseg.bench.live",
    "writers": "teleseg.bench.writers",
    "edgeplace": "teleseg.bench.edgeplace",
}


def cmd_bench(args) -> int:
    import importlib

    mod = importlib.import_module(BENCHES[args.which])
    return int(mod.main(args.rest) or 0)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    p = checks.Parser(prog="teleseg", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"teleseg {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="the simulated twin of `teleseg live`: a teleoperation "
                                    "session in the simulator, direct vs I, II, III")
    d.add_argument("--data", type=checks.data_spec, default=None,
                   help="data spec (default: 2dletters where present, else the embedded "
                        "generator)")
    d.add_argument("--n-train", type=checks.positive_int, default=8)
    d.add_argument("--letters", nargs="+", default=["B", "G", "K", "P"])
    d.add_argument("--scenario", type=checks.scenario, default="jittery-300",
                   help="link (default 300 +- 100 ms)")
    d.add_argument("--speedup", type=checks.speedup, default=2.0,
                   help="how much faster than the operator the robot finishes a letter (2)")
    d.add_argument("--plant", choices=("integrator", "arm"), default="integrator")
    d.add_argument("--scales", type=checks.scales, default=None, help=checks.SCALES_HELP)
    d.add_argument("--out", default="out/demo", help="output folder (out/demo)")
    d.set_defaults(func=cmd_demo)

    t = sub.add_parser("train", help="learn the model bank from demonstrations")
    t.add_argument("--data", type=checks.data_spec, required=True,
                   help="data spec: generated[:SEED], 2dletters, or a folder")
    t.add_argument("--out", type=checks.writable_file, required=True, help="bank file to write")
    _add_train_options(t)
    t.set_defaults(func=cmd_train)

    i = sub.add_parser("inspect", help="summary table of a bank")
    i.add_argument("bank", type=checks.existing_file)
    i.set_defaults(func=cmd_inspect)

    pl = sub.add_parser("plot", help="figures of a bank (paper Fig. 4, Fig. 5 I-II)")
    pl.add_argument("bank", type=checks.existing_file)
    pl.add_argument("--data", type=checks.data_spec, default=None,
                    help="data spec (default: the bank's own)")
    pl.add_argument("--n-train", type=checks.positive_int, default=None)
    pl.add_argument("--out", default="out/figures")
    pl.add_argument("--letters", nargs="+", default=None,
                    help="letters for Fig. 5 and the segmentation (default: those of "
                         "teleseg.viz.DEFAULT_LETTERS that the bank has)")
    pl.set_defaults(func=cmd_plot)

    b = sub.add_parser("bench", help="benchmarks: speed, recognition (Fig. 7), latency (7.2), "
                                     "fuzz (hostile input to a live Edge), faults (toxiproxy)",
                       add_help=False)
    b.add_argument("which", choices=sorted(BENCHES))
    b.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own options")
    b.set_defaults(func=cmd_bench)

    da = sub.add_parser("data", help="fetch or verify the 2Dletters data set")
    da.add_argument("action", choices=("fetch", "verify"))
    da.add_argument("--dest", default=None, help="folder (default: the user cache)")
    from ..data.fetch import DEFAULT_BASE_URL

    da.add_argument("--base-url", default=DEFAULT_BASE_URL, help=argparse.SUPPRESS)
    da.set_defaults(func=cmd_data)
    from .live import add_parsers

    add_parsers(sub)
    from .security import add_parsers as add_security_parsers

    add_security_parsers(sub)
    from .logcmd import add_parsers as add_log_parsers

    add_log_parsers(sub)
    from ..console.cli import add_parsers as add_console  # teleseg console

    add_console(sub)
    return p


def _stacks_on_sigusr1() -> None:
    """``kill -USR1 PID`` prints every thread's stack to stderr (the node's log), and the
    process goes on: what a hung node or ``teleseg live`` is waiting for."""
    import faulthandler
    import signal

    if not hasattr(signal, "SIGUSR1"):
        return
    try:
        faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)
    except (AttributeError, ValueError, OSError, RuntimeError):
        pass  # a stderr without a file descriptor (an embedding, a test's capture)


def main(argv=None) -> int:
    from .security import SecureSetupError

    _stacks_on_sigusr1()
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (DataError, BankError, ArgError, SecureSetupError) as exc:
        print(f"teleseg {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def run() -> int:
    """The ``teleseg`` command (its console script): :func:`main`, and then the objects it
    made are frozen out of the interpreter's last garbage collections (``gc.freeze``; the
    atexit handlers run, files are closed): over numba's, scikit-learn's and a bank's
    objects they cost about 0.4 s at the end of a ``teleseg train`` of 10 s. Not for
    :func:`main` called in a process that goes on (the tests)."""
    import gc

    code = main()
    gc.freeze()
    return code


if __name__ == "__main__":
    sys.exit(run())
