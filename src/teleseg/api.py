"""teleseg as a library: train a bank, recognize a stream of positions, finish a letter.

Everything a user needs is on the top-level package (``import teleseg``):

>>> import teleseg
>>> bank = teleseg.train("generated", letters="CLO", n_train=6)   # doctest: +SKIP
>>> bank = teleseg.train("2dletters")  # the paper's set-up, calibrated    # doctest: +SKIP

A :class:`Recognizer` takes the operator's pen positions as they come, ``update(x, y, t)``,
differentiates them itself, and says which letter is being drawn, how sure it is, and which
segment (HSMM state) of that letter the operator is in. A :class:`Synthesizer` finishes the
letter from wherever the robot is, faster than the operator, within the robot's limits:

>>> bank = _example_bank()
>>> demo = _example_demo("L")          # a held-out L: (T, 2) positions, cm, every bank.dt
>>> rec = teleseg.Recognizer(bank)
>>> for k, (x, y) in enumerate(demo[:60]):
...     r = rec.update(x, y, k * bank.dt)
>>> r.letter, r.posterior > 0.9, 0 <= r.segment < bank.n_states
('L', True, True)
>>> plan = teleseg.Synthesizer(bank).finish(rec, position=demo[59])
>>> plan.speedup, plan.positions.shape[1]
(2.0, 2)

Names: :func:`train` (a data spec or a :class:`~teleseg.data.Dataset` -> a calibrated
:class:`~teleseg.cloud.bank.Bank`), :func:`load` and :func:`save` (the bank file),
:class:`Recognizer` and its :class:`Recognition`, :class:`Synthesizer` (its plans are
:class:`~teleseg.synthesis.Trajectory`), :class:`~teleseg.synthesis.Limits`.
"""

from __future__ import annotations

import math
import operator
import sys
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .cloud.bank import Bank, load_bank, save_bank
from .data.dataset import Dataset
from .synthesis.trajectory import Limits, Trajectory

__all__ = ["Limits", "Recognition", "Recognizer", "Synthesizer", "Trajectory", "load", "save",
           "train"]


# --------------------------------------------------------------------------------- training
def train(data: str | Dataset = "2dletters", *, n_train: int | None = 8, letters=None,
          calibrate: bool = True, dt: float | None = None, n_states: int = 10,
          calibration_tempos=(1.0,), verbose: bool = False) -> Bank:
    """Learn a model bank: every letter's GMM, HSMM and segments, and (by default) the
    recognizer's calibration by cross-validation on the training demonstrations.

    Parameters
    ----------
    data : a data spec (``"2dletters"``, ``"generated[:SEED]"``, a folder: see
        :mod:`teleseg.data.sources`) or a :class:`~teleseg.data.Dataset`. ``"2dletters"``
        where its files are not on this machine (``teleseg data fetch``) falls back to the
        embedded letter generator, with a warning.
    n_train : train on the first ``n_train`` demonstrations of each letter (the paper: 8;
        None: all of them)
    letters : only these labels (e.g. ``"ABC"``), default all
    calibrate : cross-validate the temperature, emission tails and duration spreads
        (:func:`teleseg.recognition.calibrate.calibrate_temperature`); False gives the raw,
        overconfident bank
    dt : time step in seconds (default: the data's)
    n_states : HSMM states per letter
    calibration_tempos : operator speeds to calibrate for (default: the demonstrations' own)
    verbose : progress lines on stderr

    Returns
    -------
    Bank
    """
    from .cloud.train import TrainConfig, train_bank
    from .data import letters2d
    from .data.sources import load_dataset

    if isinstance(data, Dataset):
        ds = data if dt is None else data.with_dt(dt)
        spec = data.name
    else:
        spec = str(data)
        if spec.strip().lower() == "2dletters" and not letters2d.available():
            warnings.warn("2Dletters is not on this machine (teleseg data fetch): training on "
                          "the embedded letter generator instead", stacklevel=2)
            spec = "generated"
        ds = load_dataset(spec, dt=dt)
    if letters is not None:
        missing = [L for L in letters if L not in ds.labels]
        if missing:
            raise ValueError(f"letters {' '.join(missing)} are not in {ds.name}")
        ds = Dataset(ds.name, {L: ds[L] for L in letters})
    if n_train is not None:
        ds = ds.split(n_train)[0]
    config = TrainConfig(n_states=n_states)
    bank = train_bank(ds, config)
    bank.data["spec"] = spec
    if not calibrate:
        return bank
    from .recognition.calibrate import calibrate_temperature

    cal = calibrate_temperature(ds, config, tempos=tuple(calibration_tempos))
    bank = bank.with_calibration(cal)
    if verbose:
        print(f"trained {len(bank.labels)} letters on {ds.name}; recognizer "
              f"{bank.recognizer_summary()}", file=sys.stderr)
    return bank


def load(path: str | Path) -> Bank:
    """A bank file written by :func:`save` or ``teleseg train`` (checked: hash, shapes)."""
    return load_bank(path)


def save(bank: Bank, path: str | Path) -> str:
    """Write ``bank`` to ``path``; returns its SHA-256 (what the live nodes fetch it by)."""
    return save_bank(bank, path)


# ------------------------------------------------------------------------------ recognition
class Recognition(NamedTuple):
    """What the recognizer knows after one sample."""

    letter: str
    """The most likely letter."""
    posterior: float
    """Its (calibrated) probability given the samples so far."""
    segment: int
    """The segment of that letter being drawn: its most likely HSMM state, 0-based."""
    t: float
    """The time of the sample this is about."""
    index: int
    """That sample's index in the letter (0: the first)."""
    posteriors: dict
    """Every letter's probability."""
    scale: float = 1.0
    """With ``scales``: the size of the top letter as drawn, relative to the bank's (its most
    likely scale of the grid so far); 1 without."""


class Recognizer:
    """Online recognition of one operator's letters from pen positions.

    ``update(x, y, t)`` takes one position (cm) and its time (s). The models see position
    and velocity (eq. 1); the velocity of a sample is the central difference over its two
    neighbours (as in training), so each update reports on the sample *before* the one just
    given: the first update of a letter returns None, :meth:`end` reports on the last sample.
    Samples are expected at the bank's rate (``bank.dt``; the durations are counted in
    samples). Call :meth:`reset` (or :meth:`end`) between letters.

    Parameters
    ----------
    bank : a trained (and, for sensible posteriors, calibrated) :class:`Bank`
    noise_cm : half-width of the position sensor's uniform noise, if known (added to the
        models' spreads; the velocity noise follows from differentiating it)
    tempo : how much faster than the demonstrations the operator draws (1: the same)
    scales : recognize every letter at each of these sizes relative to the bank's,
        marginalized, and wherever on the canvas it starts
        (:class:`~teleseg.recognition.scaled.ScaledLetterFilter`); True: the default grid
        (:data:`~teleseg.recognition.adapt.SCALES`, 5 sizes over 0.75-1.33); False: off;
        None (default): the bank's setting (:func:`~teleseg.recognition.scaled.with_scales`;
        absent: off). Costs about 8-9 times the CPU of a plain update.

    With ``scales``, the same L drawn 1.25 times larger and 2 cm to the right is still an L,
    estimated 1.15 times the bank's size, and the Synthesizer finishes it at that size where it
    is drawn: 2.6 cm from the operator's own end, against 4.5 cm without ``scales`` (the
    bank's L, at the bank's place):

    >>> import teleseg
    >>> bank, demo = _example_bank(), _example_demo("L")
    >>> big = demo[0] + 1.25 * (demo - demo[0]) + (2.0, 0.0)
    >>> rec = teleseg.Recognizer(bank, scales=True)
    >>> for k, (x, y) in enumerate(big[:60]):
    ...     r = rec.update(x, y, k * bank.dt)
    >>> r.letter, r.scale
    ('L', 1.1525)
    >>> plan = teleseg.Synthesizer(bank).finish(rec, position=big[59])
    >>> round(float(np.linalg.norm(plan.positions[-1] - big[-1])), 1)
    2.6
    """

    def __init__(self, bank: Bank, noise_cm: float = 0.0, tempo: float = 1.0, scales=None):
        from .recognition import LetterFilter, SensorNoise
        from .recognition.adapt import SCALES
        from .recognition.scaled import ScaledLetterFilter, bank_scales

        if "acc" in bank.kinds:
            raise ValueError("this recognizer feeds position and velocity; the bank was "
                             "trained with acceleration features")
        if not (np.isfinite(noise_cm) and noise_cm >= 0):
            raise ValueError(f"noise_cm must be >= 0, got {noise_cm}")
        self.bank = bank
        # the features in the bank's order, out of (x, y, vx, vy)
        at = {"pos": (0, 1), "vel": (2, 3)}
        self._features = operator.itemgetter(*(i for k in bank.kinds for i in at[k]))
        noise = None
        if noise_cm > 0:  # U(-a, a) on positions; central differences: a / (sqrt(2) dt)
            noise = SensorNoise.uniform(bank.kinds, bank.n_dims, pos=noise_cm,
                                        vel=noise_cm / (np.sqrt(2.0) * bank.dt))
        if scales is None:
            scales = bank_scales(bank)
        elif scales is True:
            scales = SCALES
        elif scales is False:
            scales = None
        if scales is None:
            self.scales = None
            self.filter = LetterFilter.from_bank(bank, noise, tempo=tempo)
        else:
            self.filter = ScaledLetterFilter(bank, scales, noise, tempo=tempo)
            self.scales = self.filter.scales
        self.reset()

    def reset(self) -> None:
        """Forget the current letter; the next sample starts a new one."""
        self.filter.reset()
        self._p: list[tuple[float, float]] = []
        self._t: list[float] = []
        self.start: np.ndarray | None = None  # where the letter began (its first sample)
        self.last: Recognition | None = None

    def update(self, x: float, y: float, t: float) -> Recognition | None:
        """One pen position ``(x, y)`` in cm at time ``t`` in s; returns what is known about
        the sample before it (None on a letter's first sample)."""
        p = np.array([x, y], dtype=float)
        t = float(t)
        px = py = math.nan
        if p.shape == (self.bank.n_dims,):  # (2,): [x, y] is 1-d only of two numbers
            px, py = p.tolist()
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(t)):
            raise ValueError(f"a sample is a finite ({self.bank.n_dims}-d position, time), got "
                             f"{(x, y, t)}")
        if self._t and t <= self._t[-1]:
            raise ValueError(f"sample times must increase: {t} after {self._t[-1]}")
        self._p.append((px, py))
        self._t.append(t)
        n = len(self._p)
        if n == 1:
            self.start = p
            return None
        (x0, y0), (x1, y1) = self._p[-2], self._p[-1]
        t0, t1 = self._t[-2], self._t[-1]
        # in floats, each coordinate as numpy did it on the pair (the same operations)
        if n == 2:  # the first sample: one-sided, as np.gradient
            v = ((x1 - x0) / (t1 - t0), (y1 - y0) / (t1 - t0))
        else:  # central, on uneven spacing too (np.gradient's second-order formula)
            (xm, ym), tm = self._p[-3], self._t[-3]
            h1, h2 = t0 - tm, t1 - t0
            a, b, c, d = h1 ** 2, h2 ** 2, h2 ** 2 - h1 ** 2, h1 * h2 * (h1 + h2)
            v = ((a * x1 - b * xm + c * x0) / d, (a * y1 - b * ym + c * y0) / d)
        # keep only what the next difference needs
        if n > 3:
            del self._p[0], self._t[0]
        return self._feed((x0, y0), v, t0)

    def end(self) -> Recognition | None:
        """The pen is up: report on the letter's last sample (one-sided difference); the next
        :meth:`update` starts a new letter."""
        if len(self._p) < 2:
            out = self.last
        else:
            (x0, y0), (x1, y1) = self._p[-2], self._p[-1]
            dt = self._t[-1] - self._t[-2]
            out = self._feed((x1, y1), ((x1 - x0) / dt, (y1 - y0) / dt), self._t[-1])
        self._p, self._t = [], []
        self.start = None
        self.filter.reset()
        return out

    def _feed(self, p, v, t) -> Recognition:
        """The filter's update with the features of position ``p`` and velocity ``v`` (pairs
        of floats)."""
        if self.scales is not None:  # the scaled letters start at the origin
            sx, sy = self.start.tolist()
            p = (p[0] - sx, p[1] - sy)
        r = self.filter.update(np.array(self._features(p + v)))
        top = int(r.top)
        labels = self.bank.labels
        scale = 1.0 if self.scales is None else self.filter.scale_of(top)
        post = r.posterior.tolist()
        self.last = Recognition(labels[top], post[top], int(r.state[top]), t,
                                int(self.filter.t) - 1, dict(zip(labels, post, strict=True)),
                                scale)
        return self.last

    def letter_model(self, letter: str):
        """The HSMM of ``letter`` this recognizer follows it with, and its forward variable
        (where in the letter the operator is): with ``scales``, at the letter's most likely
        scale, placed where the letter began (absolute positions)."""
        i = self.bank.index(letter)
        f = self.filter
        if self.scales is None:
            return f.params[i], f.alpha()[i]
        j = f.scaled_index(i)
        params, alpha = f.inner.params[j], f.inner.alpha()[j]
        if self.start is not None:  # the scaled filter's letters begin at 0
            from .synthesis.placement import place_letter

            params = place_letter(params, np.zeros(self.bank.n_dims), self.start,
                                  kinds=self.bank.kinds)
        return params, alpha


# -------------------------------------------------------------------------------- synthesis
class Synthesizer:
    """The Edge's synthesis: the rest of a letter from the robot's state, ``speedup`` times
    faster than demonstrated, within ``limits`` (the fastest feasible speed-up if the
    requested one is not).

    Parameters
    ----------
    bank : Bank
    speedup : float >= 1
    limits : Limits, optional (velocity in cm/s, acceleration in cm/s^2); None: unbounded
    """

    def __init__(self, bank: Bank, speedup: float = 2.0, limits: Limits | None = None):
        if not (np.isfinite(speedup) and speedup >= 1.0):
            raise ValueError(f"speedup must be a number >= 1, got {speedup}")
        self.bank = bank
        self.speedup = float(speedup)
        self.limits = limits

    def finish(self, recognizer: Recognizer | None = None, position=None, velocity=None,
               letter: str | None = None) -> Trajectory:
        """The rest of ``letter`` (default: the recognizer's), from the robot at
        ``position`` (cm; default the letter's start) moving at ``velocity`` (cm/s, default
        at rest), from where ``recognizer`` believes the operator is in it (default: the
        letter's beginning)."""
        from .models.hsmm import initial_alpha
        from .synthesis.retime import synthesize_fast

        bank = self.bank
        if letter is None:
            if recognizer is None or recognizer.last is None:
                raise ValueError("say which letter, or give a recognizer that has seen samples")
            letter = recognizer.last.letter
        bank.index(letter)  # a label of the bank, else ValueError
        if recognizer is not None and recognizer.last is not None:
            # its state belongs to its own models (tempo, durations; size and place)
            params, alpha = recognizer.letter_model(letter)
        else:
            params = bank.letter_hsmm(letter)
            alpha = initial_alpha(params.initial_probs, params.duration_pmf)
        d = bank.n_dims
        pos = params.means[0, :d] if position is None else np.asarray(position, float)
        vel = np.zeros(d) if velocity is None else np.asarray(velocity, float)
        if pos.shape != (d,) or vel.shape != (d,):
            raise ValueError(f"position and velocity are {d}-d, got {pos.shape}, {vel.shape}")
        return synthesize_fast(params, alpha, np.concatenate([pos, vel]), bank.dt,
                               speedup=self.speedup, limits=self.limits, kinds=bank.kinds,
                               on_infeasible="fastest")


# ------------------------------------------------------------- the docstring's small examples
_EXAMPLE: dict = {}


def _example_bank() -> Bank:
    """A small calibrated bank of generated C, L and O (for the examples above)."""
    if "bank" not in _EXAMPLE:
        from .data.generator import generate_dataset

        ds = generate_dataset(letters="CLO", n_demos=8, n_samples=120, seed=3, dt=1 / 60)
        _EXAMPLE["data"] = ds
        _EXAMPLE["bank"] = train(ds, n_train=6, n_states=6)
    return _EXAMPLE["bank"]


def _example_demo(letter: str) -> np.ndarray:
    _example_bank()
    return _EXAMPLE["data"][letter].pos[6]
