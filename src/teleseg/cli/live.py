"""The live commands: ``teleseg cloud``, ``teleseg edge``, ``teleseg remote`` (one node each, a
process that runs until SIGTERM or Ctrl-C) and ``teleseg live`` (all three, a few letters with
every protocol, the session table measured on the wall clock)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from ..cloud.bank import BankError
from ..live.signals import stop_on_signals as _stop_on_signals
from . import checks


def _logging(args) -> None:
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


def _node(args, mode: str, name: str):
    from ..live.edge import wall_clock
    from ..net.zenoh_transport import DEFAULT_ENDPOINT, Node, make_config
    from .security import bank_signer, bank_verifier, secure_parts

    endpoint = args.listen if mode == "router" else args.connect
    secure = secure_parts(args, mode, endpoint)  # None without --pki
    if secure is None:
        conf, env = make_config(mode, endpoint or DEFAULT_ENDPOINT, args.zenoh_config), None
    else:
        conf, env, _ = secure
    node = Node(conf, wall_clock(getattr(args, "clock_offset", 0.0)), name, envelope=env)
    if secure is not None:  # every bank this node fetches is checked, every one it serves signed
        node.bank_verify = bank_verifier(args)
        node.bank_signer = bank_signer(args)
    return node


def node_endpoint(args) -> str:
    from ..net.zenoh_transport import DEFAULT_ENDPOINT
    from .security import SECURE_ENDPOINT

    return SECURE_ENDPOINT if getattr(args, "pki", None) else DEFAULT_ENDPOINT


def _session_log(args, name: str, live_node=None, clock=None):
    """The node's session log in ``--log-dir`` (None without one)."""
    if not getattr(args, "log_dir", None):
        return None
    from ..live.sessionlog import SessionLog, log_path

    session = getattr(args, "session", None)
    slog = SessionLog(log_path(args.log_dir, name, session), name, session,
                      clock or live_node.node.clock).capture_logging()
    if name == "edge":
        slog.attach_edge(live_node)
    elif name == "remote":
        slog.attach_remote(live_node)
    return slog


def _protocols(text: str) -> tuple[str, ...]:
    from ..protocols import PROTOCOLS

    names = tuple(v.strip() for v in text.split(","))
    bad = [p for p in names if p not in PROTOCOLS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown protocol(s) {bad} in {text!r}; known: "
                                         f"{', '.join(sorted(PROTOCOLS))}")
    return names


def _scenario(text: str) -> str | None:
    """A scenario name of teleseg.net, or 'none' (None: the transport only)."""
    if text == "none":
        return None
    from ..net.scenarios import get_scenario

    try:
        get_scenario(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _add_zenoh_options(p, router: bool = False, role: str = "") -> None:
    from ..net.zenoh_transport import DEFAULT_ENDPOINT
    from .security import SECURE_ENDPOINT, add_security_options

    if router:
        p.add_argument("--listen", default=None,
                       help=f"the embedded router's endpoint ({DEFAULT_ENDPOINT}; with --pki "
                            f"{SECURE_ENDPOINT})")
    else:
        p.add_argument("--connect", default=None,
                       help=f"the router to connect to ({DEFAULT_ENDPOINT}; with --pki "
                            f"{SECURE_ENDPOINT})")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="a Zenoh JSON5 configuration (router, peer or client) instead of "
                        "the defaults")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning"))
    add_security_options(p, role)
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="write this node's session log (MCAP) into DIR")


def _add_node_options(p, role: str) -> None:
    _add_zenoh_options(p, role=role)
    p.add_argument("--session", default="default", help="session name (default)")
    p.add_argument("--bank-hash", default=None,
                   help="SHA-256 of the bank to fetch (default: the one the Cloud announces)")
    p.add_argument("--scenario", type=_scenario, default=None,
                   help="link model applied on receipt (teleseg.net scenarios; default: the "
                        "transport only)")
    p.add_argument("--seed", type=int, default=0, help="the link model's seed")
    p.add_argument("--clock-offset", type=float, default=0.0, help=argparse.SUPPRESS)


# ------------------------------------------------------------------------------------ cloud
def cmd_cloud(args) -> int:
    from ..cloud.bank import load_bank
    from ..live.cloud import serve_bank
    from ..net.zenoh_transport import zenoh_log
    from .security import bank_signature

    _logging(args)
    if args.bank:
        bank = load_bank(args.bank)
    else:
        from .main import train_demo_bank

        bank, _ = train_demo_bank(args.data, args.n_train, Path(args.out), file=sys.stderr)
    signature = bank_signature(args, bank)  # None unless --pki
    if args.pki:
        zenoh_log()  # TLS and access-control refusals, with their reasons, in this log
    stop = _stop_on_signals()
    with _node(args, "router", "cloud") as node:  # (a --zenoh-config file sets its own mode)
        slog = _session_log(args, "cloud", clock=node.clock)
        try:
            sha = serve_bank(node, bank, signature)
            if args.teach:  # the console's record mode: retrain on taught labels, serve anew
                from ..console.teach import CloudTeacher

                CloudTeacher(node, bank, Path(args.out) / "taught",
                             sign=lambda b: bank_signature(args, b))
            where = args.listen if args.zenoh_config is None else \
                f"the {args.zenoh_config} setup"
            where = f"{where or node_endpoint(args)}" + (f" (secure: {args.auth}, access "
                                                         f"control on)" if args.pki else "")
            print(f"cloud: serving bank {sha} on {where}", flush=True)
            stop.wait()
        finally:
            if slog is not None:
                slog.close()
    return 0


# ------------------------------------------------------------------------------------- edge
def cmd_edge(args) -> int:
    from ..live.cloud import fetch_bank
    from ..live.edge import EdgeConfig, EdgeNode
    from .security import bank_verifier

    _logging(args)
    stop = _stop_on_signals()
    cfg = EdgeConfig(session=args.session, plant=args.plant, scenario=args.scenario,
                     seed=args.seed, deadman_s=args.deadman, speedup_mode=args.speedup_mode)
    with _node(args, "client", "edge") as node:
        bank = fetch_bank(node, args.bank_hash, stop=stop, verify=bank_verifier(args))
        e = EdgeNode(node, bank, cfg)
        e.banks.verify = bank_verifier(args)  # a bank taken up later is verified the same way
        print(f"edge: session {args.session}, {args.plant} at {cfg.control_hz:g} Hz, bank "
              f"{bank.content_hash[:16]}", flush=True)
        slog = _session_log(args, "edge", e)
        try:
            e.run(stop)
        finally:
            if slog is not None:
                slog.close()
    return 0


# ----------------------------------------------------------------------------------- remote
def cmd_remote(args) -> int:
    from ..live.cloud import fetch_bank
    from ..live.remote import RemoteConfig, RemoteNode, parse_operator
    from .main import TABLE_HEAD, table_row
    from .security import bank_verifier

    _logging(args)
    stop = _stop_on_signals()
    cfg = RemoteConfig(session=args.session, protocols=args.protocols, scenario=args.scenario,
                       seed=args.seed, keep_paths=args.keep_paths)
    out = open(args.json, "w") if args.json else None
    try:
        with _node(args, "client", "remote") as node:
            bank = fetch_bank(node, args.bank_hash, stop=stop, verify=bank_verifier(args))
            if args.scales is not None:  # every Remote of this node recognizes at these sizes
                from ..recognition.scaled import with_scales

                bank = with_scales(bank, args.scales)
                print("Remote: every letter recognized at sizes "
                      f"{', '.join(f'{v:g}' for v in args.scales)} of the bank's, wherever "
                      "it starts (--scales)", file=sys.stderr, flush=True)
            operator = parse_operator(args.operator, bank, args.letters, args.demo)
            r = RemoteNode(node, bank, cfg)
            slog = _session_log(args, "remote", r)
            print(TABLE_HEAD, flush=True)

            def emit(rec):
                print(table_row(rec), flush=True)
                if out is not None:
                    out.write(json.dumps(rec) + "\n")
                    out.flush()

            try:
                r.run(operator, stop, emit)
            finally:
                if slog is not None:
                    slog.close()
    except ValueError as exc:
        print(f"teleseg: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if out is not None:
            out.close()
    return 0


# ------------------------------------------------------------------------------------- live
def _interrupt_on_signals() -> None:
    """SIGINT and SIGTERM end ``teleseg live`` as Ctrl-C does (every node it started is
    stopped): SIGINT also when the process was started with it ignored (a script's background
    job is), and SIGTERM, whose default would end it and leave its nodes running. From the
    main thread only (``main`` may run in another, in a test)."""
    import signal
    import threading

    from ..live.signals import sigterm_as_interrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sigterm_as_interrupt()


def cmd_live(args) -> int:
    from ..live.run import NodeDied, run_live
    from .main import _demo_figure

    protocols = args.protocols
    scenario = args.scenario
    out = Path(args.out)
    checks.check_letters(args.letters, _labels(args.bank, args.data),
                         f"the bank {args.bank}" if args.bank else "the data")
    print(f"Live: Cloud, Edge and Remote as processes over Zenoh on this machine; the operator "
          f"replays held-out letters {' '.join(args.letters)} in real time; link "
          f"{scenario or '(the transport only)'} both ways; Edge at 250 Hz on the "
          f"{args.plant}; logs in {out}/", flush=True)
    if not args.bank:
        print("Cloud: training the model bank first (as teleseg demo does)", flush=True)
    import tempfile

    from .security import live_pki

    _interrupt_on_signals()
    with tempfile.TemporaryDirectory(prefix="teleseg-pki-") as tmp:
        pki, how = live_pki(args, tmp)
        print(how, flush=True)
        try:
            recs = run_live(args.letters, protocols, scenario, args.plant, args.bank,
                            args.data, out, args.seed, args.deadman, keep_paths=True, pki=pki,
                            remote_args=() if args.scales is None else
                            ("--scales", ",".join(map(repr, args.scales))),
                            log_dir=None if args.log_dir == "none" else args.log_dir or out)
        except (NodeDied, TimeoutError) as exc:
            print(f"teleseg: error: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("stopped: every node process was stopped", file=sys.stderr)
            return 130
    print()
    print_session_table(recs)
    traces = {(r["letter"], r["protocol"]): {k: _arr(v) for k, v in r["paths"].items()}
              for r in recs if "paths" in r}
    letters = [L for L in args.letters if all((L, p) in traces for p in protocols)]
    if letters and set(protocols) == {"direct", "I", "II", "III"}:
        fig = _demo_figure(traces, letters, out / "teleop_paths.png",
                           f"{scenario or 'the transport'}, live on the wall clock")
        print(f"wrote {fig}")
    print(f"records: {out / 'sessions.json'}")
    if args.log_dir != "none":
        print(f"session logs (MCAP): {Path(args.log_dir or out)}/*.mcap; the table again from "
              f"them: teleseg log summary {Path(args.log_dir or out)}/remote-live.mcap")
    return 0


def _labels(bank: str | None, data: str | None) -> tuple[str, ...]:
    """The labels the live system will have: the bank's, or the training data's."""
    if bank:
        from ..cloud.bank import load_bank

        return tuple(load_bank(bank).labels)
    from ..data.sources import default_spec, load_dataset

    return tuple(load_dataset(data or default_spec()).labels)


def print_session_table(recs) -> None:
    """The session table and the live figures below it: what ``teleseg live`` prints and what
    ``teleseg log summary`` prints again from the logs."""
    from .main import TABLE_HEAD, table_row

    print(TABLE_HEAD)
    for r in recs:
        print(table_row(r))
    print()
    for line in live_summary(recs):
        print(line)


def live_summary(recs: list[dict]) -> list[str]:
    """What only a live run measures: missed control deadlines, synthesis times against the
    control period per protocol, the safety filter's interventions, the clock estimate, the
    transport's hop delays."""
    import numpy as np

    done = [r for r in recs if "ticks" in r]
    if not done:
        return ["no letter ran to its end"]
    missed = sum(r["missed_deadlines"] for r in done)
    ticks = sum(r.get("deadlines", r["ticks"]) for r in done)  # due: run or skipped
    period = done[0]["control_dt"]
    work = [r["tick_work_s"] for r in done if r.get("tick_work_s")]
    out = [f"control loop: {missed} of {ticks} deadlines missed ({100 * missed / ticks:.2f} %) "
           f"at {1 / period:.0f} Hz" + (
               f"; a tick's work {1e3 * np.median([w['median'] for w in work]):.2f} ms at the "
               f"median, p99 up to {1e3 * max(w['p99'] for w in work):.2f} ms" if work else "")]
    for proto in dict.fromkeys(r["protocol"] for r in done):
        t = np.array([x for r in done if r["protocol"] == proto for x in r["plan_compute_s"]])
        if t.size:
            out.append(f"synthesis, protocol {proto}: {t.size} plans, median "
                       f"{1e3 * np.median(t):.1f} ms, max {1e3 * t.max():.1f} ms; "
                       f"{np.mean(t > period) * 100:.0f} % "
                       f"longer than the {1e3 * period:.0f} ms control period (on a worker "
                       f"thread: the loop went on)")
    ticks = sum(r.get("ticks", 0) for r in done)
    if ticks:
        n = sum(r.get("interventions", 0) for r in done)
        by = {}
        for r in done:
            for k, v in (r.get("filter_counts") or {}).items():
                by[k] = by.get(k, 0) + v
        out.append(f"safety filter: changed the Edge's command at {n} of {ticks} ticks "
                   f"({100 * n / ticks:.2f} %)" + (": " + ", ".join(
                       f"{k.lower()} {v}" for k, v in by.items() if v) if n else ""))
    hop = [r["hop_delay_ms_median"] for r in done if r.get("hop_delay_ms_median") is not None]
    p99 = [r["hop_delay_ms_p99"] for r in done if r.get("hop_delay_ms_p99") is not None]
    err = max(r["clock_error_s"] for r in done)
    out.append(f"transport Remote -> Edge (before the link model): median {np.median(hop):.2f} "
               f"ms, p99 up to {max(p99):.2f} ms; clock offset estimate within "
               f"{1e3 * err:.2f} ms")
    fwd = sum(r.get("lost_cmd") or 0 for r in done)
    back = sum(r.get("lost_back") or 0 for r in done)
    out.append(f"lost on the transport (gaps in the sequence numbers the receiver saw): "
               f"{fwd} Remote -> Edge, {back} Edge -> Remote")
    return out


def _arr(v):
    import numpy as np

    return np.asarray(v)


def add_parsers(sub) -> None:
    c = sub.add_parser("cloud", help="serve the model bank by its hash (and be the router)")
    src = c.add_mutually_exclusive_group()
    src.add_argument("--bank", type=checks.existing_file, default=None,
                     help="a bank file to serve")
    src.add_argument("--data", type=checks.data_spec, default=None,
                     help="train on this data spec first (default: 2dletters where present, "
                          "else the embedded generator)")
    c.add_argument("--n-train", type=checks.positive_int, default=8)
    c.add_argument("--out", default="out/live", help="where a trained bank is written")
    c.add_argument("--bank-sig", default=None, metavar="FILE",
                   help="with --pki: serve this signature of the bank (teleseg bank sign) "
                        "instead of signing it with the PKI folder's bank.key")
    c.add_argument("--teach", action="store_true",
                   help="retrain on labels taught from the console and serve the new banks "
                        "(kept in OUT/taught/<label>/*.csv)")
    _add_zenoh_options(c, router=True, role="router")
    c.set_defaults(func=cmd_cloud)

    e = sub.add_parser("edge", help="the Edge: the robot's side at 250 Hz on the wall clock")
    _add_node_options(e, "edge")
    e.add_argument("--plant", choices=("integrator", "arm"), default="integrator")
    e.add_argument("--speedup-mode", choices=("fixed", "fit"), default="fixed",
                   help="fit: the least speed-up (up to the Remote's) that hides the delay")
    e.add_argument("--deadman", type=checks.positive_float, default=0.1,
                   help="seconds without a message while following before the robot brakes "
                        "(0.1: six samples at 60 Hz)")
    e.set_defaults(func=cmd_edge)

    r = sub.add_parser("remote", help="the Remote: the operator's side")
    _add_node_options(r, "remote")
    r.add_argument("--operator", default="replay:",
                   help="replay:SPEC, held-out demonstrations of SPEC (default: the bank's "
                        "own data) replayed in real time")
    r.add_argument("--letters", nargs="+", default=["B", "G", "K", "P"])
    r.add_argument("--demo", type=checks.nonnegative_int, default=0,
                   help="which held-out demonstration of each letter (0: the first)")
    r.add_argument("--protocols", type=_protocols, default=("direct", "I", "II", "III"))
    r.add_argument("--json", type=checks.writable_file, default=None,
                   help="write one record per session (JSON lines)")
    r.add_argument("--scales", type=checks.scales, default=None, help=checks.SCALES_HELP)
    r.add_argument("--keep-paths", action="store_true", help=argparse.SUPPRESS)
    r.set_defaults(func=cmd_remote)

    lv = sub.add_parser("live", help="Cloud, Edge and Remote as processes: the protocols side "
                                     "by side on the wall clock (the README's main job)")
    lv.add_argument("--scenario", type=_scenario, default="jittery-300",
                    help="link model on both receipts (default jittery-300, as the demo; "
                         "'none': the transport only)")
    lv.add_argument("--protocols", type=_protocols, default=("direct", "I", "II", "III"))
    lv.add_argument("--plant", choices=("integrator", "arm"), default="integrator")
    lv.add_argument("--letters", nargs="+", default=["B", "G", "K", "P"])
    lv.add_argument("--bank", type=checks.existing_file, default=None,
                    help="serve this bank (default: train one)")
    lv.add_argument("--data", type=checks.data_spec, default=None,
                    help="data spec to train on (as teleseg demo)")
    lv.add_argument("--seed", type=int, default=7)
    lv.add_argument("--deadman", type=checks.positive_float, default=None,
                    help="the Edge's deadman time (default 0.1 s plus the link's jitter "
                         "spread)")
    lv.add_argument("--scales", type=checks.scales, default=None, help=checks.SCALES_HELP)
    lv.add_argument("--out", default="out/live")
    sg = lv.add_mutually_exclusive_group()
    sg.add_argument("--pki", default=None, metavar="DIR",
                    help="run secure from this PKI folder (default: a temporary development "
                         "PKI, made for this run and deleted after it)")
    sg.add_argument("--insecure", action="store_true",
                    help="plain TCP, no access control, nothing signed (as before issue 11)")
    lv.add_argument("--log-dir", default=None, metavar="DIR",
                    help="where every node writes its session log, MCAP (default: --out; "
                         "'none': no logs)")
    lv.set_defaults(func=cmd_live)


__all__ = ["add_parsers", "cmd_cloud", "cmd_edge", "cmd_live", "cmd_remote", "BankError"]
