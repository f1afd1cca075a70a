"""Argument checks of the ``teleseg`` commands, done before any work.

Each ``type=`` function turns the text of one option into its value or raises
:class:`argparse.ArgumentTypeError` with what is wrong; :class:`Parser` prints that as one line
(``teleseg train: error: argument --n-states: must be an integer >= 1, got 0``) and exits with
status 2, without a traceback. Checks that need more than one option (letters against the data's
labels) raise :class:`ArgError` from the command, which ``main`` turns into the same line.

>>> positive_int("3")
3
>>> speedup("2")
2.0
>>> try:
...     positive_int("0")
... except argparse.ArgumentTypeError as exc:
...     print(exc)
must be an integer >= 1, got '0'
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path


class ArgError(ValueError):
    """An argument the user can fix; ``main`` prints it as one line and exits with 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (the usage is in ``--help``)."""

    def error(self, message):  # argparse's own signature
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(text: str, kind):
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not {'an integer' if kind is int else 'a number'}: {text!r}") from None
    if kind is float and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def positive_int(text: str) -> int:
    v = _number(text, int)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return v


def nonnegative_int(text: str) -> int:
    v = _number(text, int)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return v


def positive_float(text: str) -> float:
    v = _number(text, float)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return v


def speedup(text: str) -> float:
    """The Edge's catch-up factor: a finite number >= 1 (below 1 the robot would fall further
    behind the operator; the Edge lowers a larger one that the robot's limits cannot execute to
    the fastest one they can)."""
    v = _number(text, float)
    if v < 1.0:
        raise argparse.ArgumentTypeError(
            f"a speed-up must be >= 1 (the robot catches up by moving faster), got {text!r}")
    return v


def scales(text: str) -> tuple[float, ...]:
    """The recognizer's scale grid (``--scales``): ``default`` or positive numbers separated
    by commas (:func:`teleseg.recognition.scaled.parse_scales`)."""
    from ..recognition.scaled import parse_scales

    try:
        return parse_scales(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


SCALES_HELP = ("recognize every letter at these sizes relative to the bank's, marginalized, "
               "wherever it starts on the canvas: 'default' (5 sizes over 0.75-1.33) or "
               "numbers, e.g. 0.8,1,1.25 (default: off)")


def existing_file(text: str) -> str:
    p = Path(text).expanduser()
    if not p.exists():
        raise argparse.ArgumentTypeError(f"no such file: {text}")
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"a folder, not a file: {text}")
    return str(p)


def existing_dir(text: str) -> str:
    p = Path(text).expanduser()
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"no such folder: {text}")
    return str(p)


def writable_file(text: str) -> str:
    """A file to write: its folder must exist (or be creatable under an existing one)."""
    p = Path(text).expanduser()
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"a folder, not a file: {text}")
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {text}: {parent} is not a folder")
    return str(p)


def data_spec(text: str) -> str:
    """A data spec (:mod:`teleseg.data.sources`): ``generated[:SEED]``, ``2dletters`` or a
    folder that exists."""
    low = text.strip().lower()
    if low == "generated" or low == "2dletters":
        return text
    if low.startswith("generated:"):
        try:
            int(low.split(":", 1)[1])
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"data spec {text!r}: the generator's seed must be an integer") from None
        return text
    if not Path(text).expanduser().is_dir():
        raise argparse.ArgumentTypeError(
            f"data spec {text!r}: no such folder (and not 'generated[:SEED]' or '2dletters')")
    return text


def features(text: str) -> tuple[str, ...]:
    from ..data.features import check_kinds

    try:
        return check_kinds(v.strip() for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def scenario(text: str) -> str:
    from ..net.scenarios import get_scenario

    try:
        get_scenario(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def check_letters(letters, labels, where: str) -> list[str]:
    """``letters`` if every one is among ``labels`` (of the bank or data named ``where``), else
    an :class:`ArgError` naming those that are not."""
    letters = list(letters)
    bad = [L for L in letters if L not in labels]
    if bad:
        raise ArgError(f"letter(s) {' '.join(bad)} not in {where} (it has "
                       f"{' '.join(labels)})")
    if not letters:
        raise ArgError("no letters given")
    return letters


def check_n_train(n_train: int, ds) -> None:
    """Enough demonstrations of every label for ``n_train`` training ones and a held-out one."""
    short = [L for L in ds if ds[L].n_demos <= n_train]
    if short:
        L = short[0]
        raise ArgError(f"--n-train {n_train} leaves no held-out demonstration of {L} "
                       f"({ds[L].n_demos} in {ds.name}); at most {ds[L].n_demos - 1}")


def fail(prog: str, message: str) -> int:
    """Print the one-line error of ``prog`` and return the exit status 2."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def plants(text: str) -> tuple[str, ...]:
    """A comma-separated list of plant names."""
    names = tuple(v.strip() for v in text.split(","))
    bad = [n for n in names if n not in ("integrator", "arm")]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown plant(s) {', '.join(bad)} in {text!r}; "
                                         f"known: integrator, arm")
    return names


def writable_path(text: str) -> Path:
    """:func:`writable_file` as a :class:`~pathlib.Path`."""
    return Path(writable_file(text))
