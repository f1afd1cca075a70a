"""The online filter with every letter at every scale, marginalized: size invariance within
a letter, one sample at a time (what ``Remote(..., scales=...)`` recognizes with).

:func:`teleseg.recognition.adapt.recognize_scale_invariant` is the batch form: every letter of
a start-relative bank enters the filter at each scale of a small grid
(:func:`~teleseg.recognition.adapt.scaled_params`: means times ``s``, covariances times
``s²``, durations unchanged), and a letter's likelihood is the mean over the grid
(:func:`~teleseg.recognition.adapt.marginal_over_scales`, a uniform prior on the scale).
:class:`ScaledLetterFilter` does the same online: one :class:`~teleseg.recognition.online.
LetterFilter` over the ``L S`` scaled letters, whose step is turned into a
:class:`~teleseg.recognition.online.RecognitionStep` over the bank's ``L`` letters:

* ``log_likelihood`` the marginal over the scales, ``posterior`` its tempered softmax (the
  bank's temperature, uniform prior), ``top`` its argmax: the numbers
  ``recognize_scale_invariant`` gives for the same samples (tested);
* ``state`` every letter's state at its most likely scale (the timeline the Edge gets).

It filters ``len(scales)`` times the letters (one Remote update with the 5 scales: 7.9-9.2x the
thread CPU of the plain one, :func:`teleseg.bench.writers.remote_cost`). The
sensor's noise is added to the scaled covariances (it does not grow with the letter). The
features are the Remote's: positions relative to where the pen went down.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .adapt import SCALES, _check_scales, over_scales, relative_bank, scaled_params
from .online import LetterFilter, RecognitionStep, SensorNoise


def parse_scales(text: str) -> tuple[float, ...]:
    """The scale grid of a command-line option: ``default`` (:data:`~teleseg.recognition.
    adapt.SCALES`, 5 scales over 0.75-1.33) or positive numbers separated by commas.

    >>> parse_scales("default")
    (0.75, 0.8655, 0.9987, 1.1525, 1.33)
    >>> parse_scales("0.8,1,1.25")
    (0.8, 1.0, 1.25)
    """
    t = str(text).strip()
    if t.lower() == "default":
        return SCALES
    try:
        vals = [float(v) for v in t.split(",")]
    except ValueError:
        raise ValueError(f"scales are 'default' or positive numbers separated by commas, got "
                         f"{text!r}") from None
    return tuple(float(v) for v in _check_scales(vals))


def with_scales(bank, scales):
    """``bank`` whose recognizer marginalizes over ``scales`` (kept in its ``calibration``:
    every :class:`~teleseg.protocols.remote.Remote` and :class:`teleseg.Recognizer` built on
    it without a ``scales`` of its own uses them); None removes the setting."""
    cal = {k: v for k, v in bank.calibration.items() if k != "scales"}
    if scales is not None:
        cal["scales"] = [float(s) for s in _check_scales(scales)]
    return replace(bank, calibration=cal)


def bank_scales(bank) -> tuple[float, ...] | None:
    """The scale grid ``bank``'s recognizer marginalizes over (:func:`with_scales`), or None."""
    sc = bank.calibration.get("scales")
    return None if not sc else tuple(float(s) for s in _check_scales(sc))


class ScaledLetterFilter:
    """Online filter over the letters of a start-relative bank, each at every scale of
    ``scales``, marginalized (see the module docstring). The interface the Remote uses of a
    :class:`LetterFilter`: ``reset()``, ``update(x)``, ``result()``, ``log_likelihoods(x)``
    (the emission densities of every scaled state: the novelty gate's filler), ``t``,
    ``tempo``, ``temperature``; ``inner`` is the filter over the ``L S`` scaled letters
    (letter-major: entry ``l S + j`` is letter ``l`` at ``scales[j]``)."""

    def __init__(self, bank, scales=SCALES, noise: SensorNoise | None = None,
                 tempo: float = 1.0, engine: str | None = None):
        if not bank.data.get("relative"):
            bank = relative_bank(bank)
        self.scales = tuple(float(s) for s in _check_scales(scales))
        self.n_scales = len(self.scales)
        self.inner = LetterFilter(scaled_params(bank.recognition_hsmm(tempo=tempo), self.scales),
                                  noise=noise, temperature=bank.temperature, dof=bank.dof,
                                  engine=engine)
        self.inner.tempo = float(tempo)
        self.tempo = float(tempo)
        self.temperature = float(bank.temperature)
        self.n_letters = len(bank.labels)
        self.n_states = self.inner.n_states
        self.n_features = self.inner.n_features
        self.best_scale = np.zeros(self.n_letters, dtype=int)

    def reset(self) -> None:
        self.inner.reset()
        self.best_scale = np.zeros(self.n_letters, dtype=int)

    def scale_of(self, letter: int) -> float:
        """Letter ``letter``'s most likely scale given the samples so far."""
        return self.scales[int(self.best_scale[letter])]

    def scaled_index(self, letter: int) -> int:
        """The entry of ``inner`` that is ``letter`` at its most likely scale."""
        return int(letter) * self.n_scales + int(self.best_scale[letter])

    @property
    def t(self):
        return self.inner.t

    def log_likelihoods(self, x: np.ndarray) -> np.ndarray:
        """Emission log-densities of a sample under every scaled letter's states, (L S, K)."""
        return self.inner.log_likelihoods(x)

    def _step(self, r: RecognitionStep) -> RecognitionStep:
        post, ll, self.best_scale, st, top = over_scales(r.log_likelihood, r.state,
                                                         self.n_scales, self.temperature)
        return RecognitionStep(post, ll, top, st)

    def update(self, x: np.ndarray) -> RecognitionStep:
        return self._step(self.inner.update(x))

    def result(self) -> RecognitionStep:
        return self._step(self.inner.result())
