"""What the Edge draws when the operator's letter is shifted and scaled, with the scaled
recognizer on (issue 13, placement): the error of the robot's path against the operator's own
letter, in the simulator (``teleseg demo``'s path, no live processes).

``python -m teleseg.bench.edgeplace [--bank FILE] [--quick]``

Each held-out letter (the first held-out demonstration of each of the bank's letters) is
drawn as demonstrated, then transformed:

* ``shifted``: moved by (+3, +3) and by (-3, -3) cm (the placement study's largest shift);
* ``scaled``: scaled about its centre by 0.75 and by 1.33 (the study's range);
* ``placed``: both at random, as the placement study (:func:`teleseg.bench.writers.place`,
  seeded).

Each drawing runs in :func:`teleseg.sim.teleop.run_session` over the demo's link
(``jittery-300``, seed 7), on the integrator plant at 250 Hz whose workspace is widened to
``[-20, 20]^2`` cm (so that no error comes from the walls of the default ``[-12, 12]^2`` box:
a 1.33x letter 3 cm off does not fit in it), with Protocols II and III on the calibrated rule
and ``scales=SCALES`` (the commands placed, as the system runs them), Protocol II with
``scales=SCALES`` and ``place=False`` (what the Edge drew before the commands carried the
placement), Protocol II without scales, and direct teleoperation (the delay's own error).

Per session: ``spatial_error_cm`` (the session table's: the robot against the operator's
letter at the robot's progress), ``peak_error_cm``, ``end_cm`` (the robot's last position
against the operator's last sample) and ``end_as_demo_cm`` (against the last sample of the
letter as demonstrated, untransformed: near 0 when the Edge finishes at the bank's place and
size, whatever the operator drew); whether a letter was committed, and wrongly.

No target: the issue sets none for the Edge's path. The study says how far the committed
completion is from the operator's letter once the recognizer handles the placement, with the
command carrying the letter's start and scale (the real Edge places the letter) and without
(``place=False``: the bank's letter at the bank's place and size).

``teleseg bench edgeplace`` (``python -m teleseg.cli.main bench edgeplace``) runs it too.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

CONDITIONS = ("as drawn", "shifted", "scaled", "placed")
SHIFTS = ((3.0, 3.0), (-3.0, -3.0))
SCALE_ENDS = (0.75, 1.33)
WORKSPACE_CM = 20.0
ARMS = (("direct", False), ("II", False), ("II", True), ("II", "carried"), ("III", "carried"))
"""(protocol, scales): False (absolute positions, no scales); True: ``scales=SCALES`` with
``place=False`` (the commands carry no placement: the Edge draws the bank's letter at the
bank's place and size, the system before placement was carried); ``"carried"``:
``scales=SCALES`` as the system runs them, the commands carrying the letter's ``origin`` and
``scale`` and the Edge synthesizing the placed letter
(:func:`teleseg.protocols.edge.command_model`)."""


def transforms(pos: np.ndarray, rng) -> dict[str, list[np.ndarray]]:
    """The drawings of one letter ``pos`` (T, 2) per condition."""
    from .writers import place

    c = pos.mean(0)
    return {"as drawn": [pos],
            "shifted": [pos + np.asarray(s) for s in SHIFTS],
            "scaled": [c + s * (pos - c) for s in SCALE_ENDS],
            "placed": [place(pos[None], rng)[0]]}


def _plant():
    from ..plants import IntegratorPlant, RobotLimits

    return IntegratorPlant(RobotLimits(workspace=((-WORKSPACE_CM, WORKSPACE_CM),) * 2),
                           dt=1.0 / 250.0)


def session(bank, drawn: np.ndarray, demo: np.ndarray, letter: str, protocol: str,
            scaled, scenario: str = "jittery-300") -> dict:
    """One session's record (the module docstring's numbers)."""
    from ..recognition import calibrated_rule
    from ..recognition.adapt import SCALES
    from ..sim.teleop import SessionConfig, run_session

    kw = {"rule": calibrated_rule()} if protocol in ("II", "III") else {}
    if scaled:
        kw["scales"] = SCALES
    if scaled is True:
        kw["place"] = False
    config = SessionConfig(protocol=protocol, scenario=scenario, seed=7, remote_kw=kw)
    r = run_session(bank, drawn, letter, _plant(), config, keep_trace=True)
    end = np.asarray(r.trace["pos"])[-1]
    return {"protocol": protocol, "scaled": scaled, "letter": letter,
            "spatial_error_cm": r.spatial_error_cm, "peak_error_cm": r.peak_error_cm,
            "end_cm": float(np.linalg.norm(end - drawn[-1])),
            "end_as_demo_cm": float(np.linalg.norm(end - demo[-1])),
            "committed": r.executed_letter is not None, "wrong_commit": bool(r.wrong_commit),
            "violations": r.limit_violations, "hidden_s": r.hidden_latency_s}


def run(bank, test, letters, seed: int = 0, arms=ARMS, log=None) -> list[dict]:
    rng = np.random.default_rng(seed)
    recs = []
    for L in letters:
        demo = test[L].pos[0]
        for cond, drawings in transforms(demo, rng).items():
            for drawn in drawings:
                for protocol, scaled in arms:
                    recs.append(dict(session(bank, drawn, demo, L, protocol, scaled),
                                     condition=cond))
        if log:
            log(f"  {L}: {len(recs)} sessions")
    return recs


def _arm(r) -> str:
    return r["protocol"] + {False: "", True: ", scales, placement not sent",
                            "carried": ", scales, placed"}[r["scaled"]]


def table(recs: list[dict]) -> list[str]:
    """Means over the sessions of each condition and protocol."""
    out = ["| protocol | condition | sessions | committed | wrong | spatial err cm | peak err cm "
           "| end vs operator's end cm | end vs the letter as demonstrated cm |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    arms = list(dict.fromkeys(_arm(r) for r in recs))
    for a in arms:
        for c in CONDITIONS:
            rs = [r for r in recs if _arm(r) == a and r["condition"] == c]
            if not rs:
                continue
            m = {k: float(np.mean([r[k] for r in rs])) for k in
                 ("spatial_error_cm", "peak_error_cm", "end_cm", "end_as_demo_cm")}
            com = np.mean([r["committed"] for r in rs])
            wrong = np.mean([r["wrong_commit"] for r in rs])
            out.append(f"| {a} | {c} | {len(rs)} | {com:.2f} | {wrong:.2f} | "
                       f"{m['spatial_error_cm']:.2f} | {m['peak_error_cm']:.2f} | "
                       f"{m['end_cm']:.2f} | {m['end_as_demo_cm']:.2f} |")
    return out


def main(argv=None) -> int:
    from ..cli import checks

    p = checks.Parser(prog="python -m teleseg.bench.edgeplace", description=__doc__.splitlines()[0])
    p.add_argument("--bank", type=checks.existing_file, default=None,
                   help="the bank (default: train the demo's, on 2Dletters where present)")
    p.add_argument("--quick", action="store_true", help="4 letters (B G K P)")
    p.add_argument("--letters", nargs="+", default=None)
    p.add_argument("--seed", type=checks.nonnegative_int, default=0)
    p.add_argument("--out", default="out/bench/edgeplace")
    args = p.parse_args(argv)
    from ..cli.main import train_demo_bank
    from ..cloud.bank import load_bank
    from ..data.sources import load_dataset

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        if args.bank:
            bank = load_bank(args.bank)
            letters = checks.check_letters(args.letters or (
                ["B", "G", "K", "P"] if args.quick else bank.labels), bank.labels, "the bank")
            if not bank.data.get("spec"):
                raise checks.ArgError("the bank does not say which data it was trained on")
            n = int(bank.data["n_demos"][bank.labels[0]])
            test = load_dataset(bank.data["spec"], dt=bank.dt).split(n)[1]
        else:
            bank, test = train_demo_bank(None, 8, out, file=sys.stderr, letters=args.letters)
            letters = args.letters or (["B", "G", "K", "P"] if args.quick else bank.labels)
    except (checks.ArgError, ValueError) as exc:
        return checks.fail(p.prog, str(exc))
    c0, w0 = time.process_time(), time.perf_counter()
    recs = run(bank, test, letters, args.seed, log=lambda s: print(s, file=sys.stderr))
    lines = [f"Edge completion against the operator's letter, {len(letters)} letters "
             f"(seed {args.seed}; {time.perf_counter() - w0:.0f} s wall, "
             f"{time.process_time() - c0:.0f} s CPU)", "", *table(recs)]
    print("\n".join(lines))
    (out / "edgeplace.json").write_text(json.dumps(recs))
    (out / "edgeplace.md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
