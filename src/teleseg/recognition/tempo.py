"""The operator's tempo, from the letters they have finished.

Why
---
The recognizer's timing is sharp (:meth:`teleseg.models.hsmm.DurationModel.sharpened`): it
expects every state to last about as long as in the demonstrations. An operator who draws a
tenth faster than the demonstrators breaks that bet at once (the tempo study of
:mod:`teleseg.bench.recognition`: on 2Dletters, error at 30 % of the letter from 0.091 to 0.189;
a quarter faster, at 50 % from 0.015 to 0.159). The models of the same motions drawn ``s`` times
as fast are known exactly (:meth:`teleseg.cloud.bank.Bank.recognition_hsmm` with ``tempo=s``:
durations divided by ``s``, velocities times ``s``), and with them the error is back to that at
the demonstrations' speed. What is left is to know ``s``.

An operator's speed changes little from one letter to the next. Once a letter is done, the
Remote knows how many samples it took and, at pen-up, which letter it was (recognition at
100 % of a letter is right, bar a noisy sensor's rare slip); the bank knows how long that
letter lasts at the demonstrations' tempo. Their ratio is one measurement of the tempo.

The estimate
------------
The median, in log, of the last ``window`` measurements (one misrecognized or interrupted letter
does not move it), rounded to a grid of steps of ``step`` in log so that the Remote rebuilds
its filter only when the tempo really moved, and that an operator at the demonstrations' speed
keeps exactly the tempo-1 models. A measurement outside ``bounds`` (a letter abandoned half-way,
a pause) is not a tempo and is ignored. Before the first letter the tempo is 1.
"""

from __future__ import annotations

from collections import deque

import numpy as np

TEMPO_BOUNDS = (0.5, 2.0)
"""Tempos a measurement may show; outside, the letter is not counted."""
TEMPO_STEP = 0.025
"""The estimate's grid: tempos ``(1 + step)**n`` (2.5 % apart)."""
TEMPO_WINDOW = 5
"""Letters the median runs over."""


class TempoTracker:
    """Estimate an operator's tempo from the lengths of the letters they finished.

    Parameters
    ----------
    expected_lengths : array (L,), every letter's length in samples at the demonstrations'
        tempo (:attr:`teleseg.cloud.bank.Bank.expected_lengths`)
    window : letters the median runs over
    step : relative step of the estimate's grid (0: no rounding)
    bounds : (low, high) tempos a measurement may show

    ``observe(letter, n_samples)`` after each letter; ``tempo`` is the current estimate (1
    before any letter); ``reset()`` forgets the operator.
    """

    def __init__(self, expected_lengths, window: int = TEMPO_WINDOW, step: float = TEMPO_STEP,
                 bounds: tuple[float, float] = TEMPO_BOUNDS):
        e = np.asarray(expected_lengths, dtype=float)
        if e.ndim != 1 or e.size == 0 or not np.all(np.isfinite(e) & (e > 0)):
            raise ValueError("expected lengths must be a non-empty 1-d array of positive "
                             "numbers of samples")
        if int(window) != window or window < 1:
            raise ValueError(f"window must be a whole number of letters >= 1, got {window}")
        if not (np.isfinite(step) and 0 <= step < 1):
            raise ValueError(f"step must be from 0 to 1 (a relative grid step), got {step}")
        lo, hi = (float(b) for b in bounds)
        if not (0 < lo <= 1 <= hi < np.inf):
            raise ValueError(f"bounds must be 0 < low <= 1 <= high, got {bounds}")
        self.expected_lengths = e
        self.window = int(window)
        self.step = float(step)
        self.bounds = (lo, hi)
        self._log = deque(maxlen=self.window)
        self.tempo = 1.0

    def reset(self) -> None:
        """A new operator: back to tempo 1."""
        self._log.clear()
        self.tempo = 1.0

    @property
    def measurements(self) -> tuple[float, ...]:
        """The tempos of the letters the estimate runs over, oldest first."""
        return tuple(float(np.exp(v)) for v in self._log)

    def observe(self, letter: int, n_samples: int) -> float:
        """A letter ``letter`` (index into the expected lengths) took ``n_samples`` samples;
        returns the new estimate."""
        if not 0 <= int(letter) < self.expected_lengths.size or int(letter) != letter:
            raise ValueError(f"letter must be an index below {self.expected_lengths.size}, "
                             f"got {letter}")
        if not (np.isfinite(n_samples) and n_samples > 0):
            raise ValueError(f"a letter's length must be a positive number of samples, "
                             f"got {n_samples}")
        s = self.expected_lengths[int(letter)] / float(n_samples)
        lo, hi = self.bounds
        if lo <= s <= hi:
            self._log.append(np.log(s))
            m = float(np.median(self._log))
            if self.step > 0:
                g = np.log1p(self.step)
                m = round(m / g) * g
            self.tempo = float(np.clip(np.exp(m), lo, hi))
        return self.tempo
