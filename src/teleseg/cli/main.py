"""``teleseg``: train, inspect and plot the model bank; fetch data; run the demo.

Every sub-command is one function ``cmd_<name>(args) -> int``; errors the user can fix
(bad data, a damaged bank) are printed as one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..cloud.bank import Bank, BankError, load_bank, save_bank
from ..data.dataset import DataError


def _train_config(args):
    from ..cloud.train import TrainConfig

    return TrainConfig(n_states=args.n_states, max_iter=args.max_iter, reg=args.reg,
                       duration_kind=args.duration_kind,
                       kinds=tuple(args.features.split(",")))


def _add_train_options(p):
    p.add_argument("--n-states", type=int, default=10, help="HSMM states per letter (10)")
    p.add_argument("--max-iter", type=int, default=50, help="EM iteration cap (50)")
    p.add_argument("--reg", type=float, default=1e-3,
                   help="covariance regularization relative to data variance (1e-3)")
    p.add_argument("--duration-kind", choices=("gaussian", "lognormal"), default="gaussian")
    p.add_argument("--features", default="pos,vel", help="features of eq. 1 (pos,vel)")
    p.add_argument("--n-train", type=int, default=None,
                   help="train on the first N demonstrations of each label (the paper: 8)")
    p.add_argument("--dt", type=float, default=None,
                   help="time step in s (default: the data's; the paper's timing is 1/60)")
    p.add_argument("--no-calibrate", action="store_true",
                   help="skip the cross-validated calibration of the recognizer's confidence")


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
        f"recognizer temperature {bank.temperature:.3g}"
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

    ds = _load_training_data(args.data, args.n_train, args.dt)
    print(f"training on {ds.name}: {len(ds)} labels, "
          f"{sum(ds[L].n_demos for L in ds)} demonstrations, dt {ds.dt:g} s", file=sys.stderr)
    bar = Progress()
    config = _train_config(args)
    bank = train_bank(ds, config, progress=bar)
    bar.close()
    bank.data["spec"] = args.data
    if not args.no_calibrate:
        bank = _calibrated(bank, ds, config)
    digest = save_bank(bank, args.out)
    print(bank_summary(bank))
    print(f"\nwrote {args.out} (sha256 {digest})")
    return 0


def _calibrated(bank, ds, config):
    import time

    from ..recognition.calibrate import calibrate_temperature

    if min(ds[L].n_demos for L in ds) < 3:
        print("calibration skipped: it needs 3 demonstrations per label", file=sys.stderr)
        return bank
    t0 = time.perf_counter()
    cal = calibrate_temperature(ds, config)
    print(f"  calibrate  temperature {cal['temperature']:.3g} (2-fold cross-validation, "
          f"{time.perf_counter() - t0:.1f} s)", file=sys.stderr)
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
    ds = _load_training_data(spec, n_train, bank.dt if spec else None)
    if ds.fingerprint() != bank.data["fingerprint"]:
        print(f"note: data {spec!r} is not the bank's training data (fingerprint differs); "
              f"drawing it anyway", file=sys.stderr)
    return write_figures(bank, ds, out, letters=letters)


def cmd_plot(args) -> int:
    bank = load_bank(args.bank)
    n_train = args.n_train if args.n_train is not None else None
    paths = _figures(bank, args.data, n_train, Path(args.out), tuple(args.letters))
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


def cmd_demo(args) -> int:
    from ..cloud.train import TrainConfig, train_bank
    from ..data.sources import load_dataset

    out = Path(args.out)
    ds = load_dataset(args.data)
    train, test = ds.split(args.n_train)
    print(f"Cloud: training the model bank on {ds.name} ({len(ds)} letters, {args.n_train} "
          f"demonstrations each)")
    bank = train_bank(train, TrainConfig())
    bank.data["spec"] = args.data
    bank = _calibrated(bank, train, TrainConfig())
    digest = save_bank(bank, out / "bank.tsb")
    print(bank_summary(bank))
    print(f"\nwrote {out / 'bank.tsb'} (sha256 {digest})")
    for p in write_figures_safe(bank, train, out / "figures"):
        print(f"wrote {p}")
    return 0


def write_figures_safe(bank, ds, out):
    from ..viz.figures import write_figures

    letters = [L for L in ("A", "G", "H", "B", "P", "K") if L in bank.labels]
    return write_figures(bank, ds, out, letters=letters)


BENCHES = {
    "speed": "teleseg.bench.speed",
    "recognition": "teleseg.bench.recognition",
    "latency": "teleseg.bench.latency",
}


def cmd_bench(args) -> int:
    import importlib

    mod = importlib.import_module(BENCHES[args.which])
    return int(mod.main(args.rest) or 0)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    p = argparse.ArgumentParser(prog="teleseg", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"teleseg {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="the main job on the embedded default data")
    d.add_argument("--data", default="generated", help="data spec (default: generated)")
    d.add_argument("--n-train", type=int, default=8)
    d.add_argument("--out", default="out/demo", help="output folder (out/demo)")
    d.set_defaults(func=cmd_demo)

    t = sub.add_parser("train", help="learn the model bank from demonstrations")
    t.add_argument("--data", required=True,
                   help="data spec: generated[:SEED], 2dletters, or a folder")
    t.add_argument("--out", required=True, help="bank file to write")
    _add_train_options(t)
    t.set_defaults(func=cmd_train)

    i = sub.add_parser("inspect", help="summary table of a bank")
    i.add_argument("bank")
    i.set_defaults(func=cmd_inspect)

    pl = sub.add_parser("plot", help="figures of a bank (paper Fig. 4, Fig. 5 I-II)")
    pl.add_argument("bank")
    pl.add_argument("--data", default=None, help="data spec (default: the bank's own)")
    pl.add_argument("--n-train", type=int, default=None)
    pl.add_argument("--out", default="out/figures")
    pl.add_argument("--letters", nargs="+", default=["A", "G", "H", "B", "P", "K"])
    pl.set_defaults(func=cmd_plot)

    b = sub.add_parser("bench", help="benchmarks: speed, recognition (Fig. 7), latency (7.2)",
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
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (DataError, BankError) as exc:
        print(f"teleseg: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
