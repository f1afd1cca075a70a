"""Every benchmark target, written once, with where it comes from.

A :class:`Target` is a bound on one measured number and its *source*: ``paper`` (Tian et al.),
``anchor`` (a measured value we must not fall behind), ``goal`` (ours, naming the issue), or
``real time`` (a deadline of the running system). Benchmarks print one ``PASS:``/``FAIL:`` line
per target (:meth:`Target.line`) and a full run exits 1 when one fails (:func:`exit_status`);
``--quick`` runs never do.

>>> t = Target("bank_s", "<=", 5.0, "whole bank trains in <= 5 s", "our goal")
>>> t.passed(4.2), t.passed(6.0)
(True, False)
>>> t.line(4.2)
'PASS: whole bank trains in <= 5 s (4.2) [our goal]'
>>> exit_status([True, False], quick=True), exit_status([True, False], quick=False)
(0, 1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Target:
    key: str  # the measured number's key in the benchmark's record
    op: str  # "<=" or ">="
    bound: float
    text: str  # what is asked, in words
    source: str  # paper / anchor / goal (issue) / real time

    def passed(self, value) -> bool:
        if value is None or not math.isfinite(float(value)):
            return False
        return value <= self.bound if self.op == "<=" else value >= self.bound

    def line(self, value, passed: bool | None = None) -> str:
        ok = self.passed(value) if passed is None else passed
        shown = "-" if value is None else f"{value:.3g}"
        return f"{'PASS' if ok else 'FAIL'}: {self.text} ({shown}) [{self.source}]"


def exit_status(passed, quick: bool) -> int:
    """1 when a full run (not ``--quick``) missed a target, else 0."""
    return 1 if not quick and not all(passed) else 0


# ------------------------------------------------------------------------- training (Cloud)
TRAIN_BANK_S = Target("train_bank_s", "<=", 5.0, "whole bank trains in <= 5 s",
                      "our goal (2 cores)")
TRAIN_COMMAND_S = Target("train_command_s", "<=", 10.0,
                         "`teleseg train` on 2Dletters, calibration included, <= 10 s",
                         "goal, issue 12")

# ---------------------------------------------------------------------------- speed bench
SPEED = (
    Target("online_update_us_median", "<=", 100.0, "online update median <= 100 us",
           "our goal"),
    Target("online_update_noisy_us_median", "<=", 100.0,
           "online update median <= 100 us, the noisy sensor's recognizer", "our goal"),
    Target("online_update_us_p99", "<=", 500.0, "online update p99 <= 500 us", "our goal"),
    Target("oracle_ratio", ">=", 12.0,
           "online update >= 12x faster than the pure reference step", "goal, issue 12"),
    Target("oracle_ratio_noisy", ">=", 12.0,
           "the same, the noisy sensor's recognizer", "goal, issue 12"),
    Target("letters_us_260", "<=", 500.0, "one update of 260 letters <= 0.5 ms",
           "goal, issue 12"),
    Target("letters_linearity", "<=", 1.5,
           "cost linear in the letters: per letter at 2,600 <= 1.5x that at 26",
           "goal, issue 12"),
    Target("sessions_at_60hz", ">=", 1000,
           ">= 1,000 operators at 60 Hz on one core, 26 letters", "goal, issue 12"),
    Target("rescore_ratio", ">=", 50.0, "online update >= 50x faster than hmmlearn re-scoring",
           "our goal"),
    Target("synthesis_ms_median", "<=", 2.0, "200-step synthesis <= 2 ms", "our goal"),
    TRAIN_BANK_S,
    TRAIN_COMMAND_S,
)

# ------------------------------------------------------------------------------ arm bench
ARM_RMS_CM = Target("rms_cm", "<=", 0.1,
                    "every plant tracks every reference within 0.1 cm RMS", "our goal")
ARM_STEP_P99_US = Target("step_p99_us", "<=", 2000.0,
                         "one control step's p99 within the 2 ms period at 500 Hz",
                         "real time")

# ------------------------------------------------------------------------ simulator bench
SIM_SPEEDUP = Target("speedup", ">=", 100.0, "simulator speed-up over real time >= 100x",
                     "our goal")
