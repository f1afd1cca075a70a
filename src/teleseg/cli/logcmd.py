"""``teleseg log summary FILE...``: the session table again, from the nodes' session logs
(MCAP, :mod:`teleseg.live.sessionlog`) alone: the same rows and live figures that
``teleseg live`` printed."""

from __future__ import annotations

import sys


def cmd_log_summary(args) -> int:
    from ..live.sessionlog import summary_records
    from .live import print_session_table

    try:
        recs = summary_records(args.files)
    except ValueError as exc:
        print(f"teleseg: error: {exc}", file=sys.stderr)
        return 2
    if not recs:
        print(f"teleseg: error: no letter in {' '.join(args.files)} (the Remote's log holds "
              f"the letters: remote-<session>.mcap)", file=sys.stderr)
        return 2
    print_session_table(recs)
    return 0


def add_parsers(sub) -> None:
    lg = sub.add_parser("log", help="session logs (MCAP) of the live nodes")
    what = lg.add_subparsers(dest="log_command", required=True)
    s = what.add_parser("summary", help="the session table recomputed from the logs alone")
    s.add_argument("files", nargs="+", metavar="FILE", help="session logs (.mcap)")
    s.set_defaults(func=cmd_log_summary)
