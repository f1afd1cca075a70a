"""``teleseg console``: the operator's console in the browser (the Remote and a web server);
``--with-robot`` also starts a local Cloud and Edge as processes (:mod:`teleseg.live.run`), so
one command shows the whole system."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["add_parsers", "cmd_console"]


def cmd_console(args) -> int:
    from ..cli.live import _logging, _node, _stop_on_signals
    from ..cloud.bank import BankError
    from ..live.cloud import fetch_bank
    from ..live.run import NodeDied, Processes, cloud_args, free_port, start_nodes
    from .server import Console, max_jitter

    try:
        import websockets  # noqa: F401
    except ImportError:
        print("teleseg: error: the console needs websockets: pip install 'teleseg[console]'",
              file=sys.stderr)
        return 2
    if (args.bank or args.data) and not args.with_robot:
        print("teleseg: error: --bank and --data are for the Cloud that --with-robot starts; "
              "without it the console fetches the running Cloud's bank", file=sys.stderr)
        return 2
    if args.bank and not Path(args.bank).is_file():
        print(f"teleseg: error: --bank {args.bank}: no such file", file=sys.stderr)
        return 2
    _logging(args)
    stop = _stop_on_signals()
    out = Path(args.out)
    procs = None
    console = None
    try:
        if args.with_robot:
            procs = Processes(out)
            args.connect = f"tcp/127.0.0.1:{free_port()}"
            deadman = 0.1 + 2.0 * max_jitter()
            procs.start("cloud", *cloud_args(args.connect, args.bank, args.data, out),
                        "--out", str(out), "--teach")  # taught labels in OUT/taught
            start_nodes(procs, args.connect, (), (), out / "unused.json", session=args.session,
                        plant=args.plant, deadman_s=deadman, cloud=False, remote=False)
            print(f"console: started a Cloud (router {args.connect}) and an Edge ({args.plant},"
                  f" deadman {deadman:g} s); their logs in {out}/", flush=True)
            if not args.bank:
                print("console: the Cloud trains the model bank first (about a minute; next "
                      f"time --bank {out / 'bank.tsb'} starts at once)", flush=True)
        with _node(args, "client", "console") as node:
            bank = _wait_bank(node, args, procs, stop, fetch_bank)
            console = Console(node, bank, session=args.session, protocol=args.protocol,
                              scenario=args.scenario or "none", seed=args.seed,
                              record_root=Path(args.record_root))
            url = console.serve(args.host, args.port)
            print(f"console: bank {bank.content_hash[:16]} ({len(bank.labels)} labels); "
                  f"session {args.session}; open {url}", flush=True)
            while not stop.wait(0.5):
                if procs is not None:
                    procs.check()
    except NodeDied as exc:
        print(f"teleseg: error: {exc}", file=sys.stderr)
        return 1
    except (BankError, OSError) as exc:
        print(f"teleseg: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if console is not None:
            console.close()
        if procs is not None:
            procs.stop_all()
    return 0


def _wait_bank(node, args, procs, stop, fetch_bank):
    """The Cloud's bank (while it trains, the Cloud and Edge are checked every few s)."""
    from ..cloud.bank import BankError

    end = time.monotonic() + args.bank_timeout
    while True:
        try:
            return fetch_bank(node, args.bank_hash, timeout=5.0, stop=stop)
        except BankError:
            if procs is not None:
                procs.check()
            if stop.is_set() or time.monotonic() > end:
                raise


def _scenario(text: str) -> str:
    from .server import PAGE_SCENARIOS

    if text not in PAGE_SCENARIOS:
        raise argparse.ArgumentTypeError(f"scenario {text!r}: one of "
                                         f"{', '.join(PAGE_SCENARIOS)}")
    return text


def add_parsers(sub) -> None:
    from ..cli.live import _add_zenoh_options
    from .server import PAGE_PROTOCOLS

    c = sub.add_parser("console", help="the operator's console in the browser: draw letters, "
                                       "watch the robot finish them")
    _add_zenoh_options(c)
    c.add_argument("--session", default="default", help="session name (default)")
    c.add_argument("--bank-hash", default=None,
                   help="SHA-256 of the bank to fetch (default: the one the Cloud announces)")
    c.add_argument("--bank-timeout", type=float, default=600.0, help=argparse.SUPPRESS)
    c.add_argument("--scenario", type=_scenario, default="none",
                   help="network scenario of the first letter, both ways (the page changes it;"
                        " applied in this process: start the Edge without --scenario)")
    c.add_argument("--protocol", choices=PAGE_PROTOCOLS, default="II",
                   help="protocol of the first letter (the page changes it)")
    c.add_argument("--seed", type=int, default=0, help="the link models' seed")
    c.add_argument("--host", default="127.0.0.1", help="the web server's address (127.0.0.1)")
    c.add_argument("--port", type=int, default=8765, help="its port (8765; 0: a free one)")
    c.add_argument("--with-robot", action="store_true",
                   help="also start a local Cloud (the router) and Edge as processes")
    c.add_argument("--bank", default=None, help="with --with-robot: the bank file the Cloud "
                                                "serves (default: it trains one)")
    c.add_argument("--data", default=None, help="with --with-robot: the data spec the Cloud "
                                                "trains on (as teleseg demo)")
    c.add_argument("--plant", choices=("integrator", "arm"), default="integrator")
    c.add_argument("--out", default="out/console", help="logs (and the trained bank)")
    c.add_argument("--record-root", default="out/console/recordings",
                   help="where record mode saves drawings (ROOT/<label>/*.csv)")
    c.set_defaults(func=cmd_console)
