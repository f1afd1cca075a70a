"""Knowing when the motion is not in the bank.

The posterior over letters is relative: whatever the operator draws (a letter the bank does not
have, a scribble, a pause), some letter is on top, and a tempered posterior of 0.99 says only
that it explains the samples much better than the *other letters*, not that it explains them
well. A protocol that commits on it sends the robot off on a letter nobody drew.

The absolute test: a filler model
---------------------------------
Keyword spotters compare a word's model with a *filler* (garbage) model that any speech fits
moderately. Here the filler is every state of every letter at once, without order or
durations: ``log f(x) = log mean_{l,k} p(x | state k of letter l)``, per sample. A motion the
top letter explains gains on the filler sample after sample (its states come in the letter's
order and at its pace); a motion outside the bank can match the filler's states locally but no
letter's sequence, so the top letter's gain stalls or falls. :class:`NoveltyGate` watches the
gain per sample over the last :data:`WINDOW` samples,

    z_t = ([ll_top(t) - ll_top(t - W)] - [filler(t - W + 1 .. t)]) / W,

and also over the whole prefix (``z⁰_t``: from the first sample). The motion is *known* while
both are at least the top letter's thresholds, a low quantile (:data:`QUANTILE`) of the same
statistics on the bank's own training demonstrations, recognized by the calibrated filter
(:func:`calibrate_novelty`, stored as ``bank.calibration["novelty"]``) minus
:data:`MARGIN` nats per sample for the operator who is not a demonstrator. No test data is
involved. While a motion is not known, the gate sets every letter's posterior to 0
(:meth:`NoveltyGate.apply`): no commit rule fires, Protocol III releases nothing, and the Edge
follows the samples (direct teleoperation). A pause at the pen's rest is caught the same way:
the sharp durations make staying in a state far longer than any demonstration cost the top
letter what the filler does not pay.
"""

from __future__ import annotations

import numpy as np

from .online import RecognitionStep

WINDOW = 10
"""Samples the windowed gain runs over (the calibrated commit rule's window)."""
QUANTILE = 0.02
"""Share of the training demonstrations' samples (per letter) below the threshold."""
MARGIN = 0.25
"""Nats per sample below the training quantile that still count as known (a new hand)."""
START = 10
"""Samples before the gate judges anything (the gain needs a window)."""
PROGRESS_GRID = (0.0, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
"""Minimum progress values :func:`progress_mask` is studied at (the open-set trade-off)."""


def filler_loglik(emission_ll: np.ndarray) -> np.ndarray:
    """Log-density of the filler model from per-state emission log-densities (..., L, K)."""
    a = emission_ll.reshape(emission_ll.shape[:-2] + (-1,))
    m = a.max(-1, keepdims=True)
    return (m[..., 0] + np.log(np.exp(a - m).mean(-1)))


def gains(loglik: np.ndarray, filler: np.ndarray, window: int = WINDOW) -> tuple[np.ndarray,
                                                                                  np.ndarray]:
    """Windowed and cumulative gains per sample of every letter over the filler.

    ``loglik`` (..., T, L) prefix log-likelihoods, ``filler`` (..., T) per-sample filler
    log-densities. Returns ``(z, z0)``, each (..., T, L); ``z`` at ``t < window`` is the
    cumulative gain.
    """
    T = loglik.shape[-2]
    cf = np.cumsum(filler, -1)[..., None]  # (..., T, 1)
    t = np.arange(1, T + 1)[:, None]
    z0 = (loglik - cf) / t
    z = z0.copy()
    if T > window:
        dl = loglik[..., window:, :] - loglik[..., :-window, :]
        df = cf[..., window:, :] - cf[..., :-window, :]
        z[..., window:, :] = (dl - df) / window
    return z, z0


def calibrate_novelty(bank, x: np.ndarray, y: np.ndarray, quantile: float = QUANTILE,
                      margin: float = MARGIN, window: int = WINDOW, engine=None,
                      scales=None) -> dict:
    """Per-letter thresholds of :class:`NoveltyGate` from training features ``x`` (n, T, D)
    of letters ``y`` (n,), recognized with ``bank``'s calibrated filter (with ``scales``: the
    scale-invariant one of :func:`teleseg.recognition.adapt.recognize_scale_invariant`, its
    filler over every scaled state). JSON-ready."""
    from .online import recognize_batch

    params = bank.recognition_hsmm()
    if scales is None:
        r = recognize_batch(params, x, temperature=bank.temperature, dof=bank.dof,
                            engine=engine)
    else:
        from .adapt import recognize_scale_invariant, scaled_params

        r = recognize_scale_invariant(bank, x, scales, engine=engine)
        params = scaled_params(params, scales)
    filler = batch_filler(params, x, bank.dof)
    z, z0 = gains(r.log_likelihood, filler, window)
    L = len(bank.labels)
    thr, thr0 = [], []
    for m in range(L):
        sel = y == m
        if not sel.any():
            thr.append(None)
            thr0.append(None)
            continue
        thr.append(float(np.quantile(z[sel, START:, m], quantile) - margin))
        thr0.append(float(np.quantile(z0[sel, START:, m], quantile) - margin))
    return {"window": int(window), "quantile": quantile, "margin": margin,
            "threshold": thr, "threshold_start": thr0,
            "scales": None if scales is None else [float(v) for v in scales]}


def known_mask(loglik: np.ndarray, filler: np.ndarray, top: np.ndarray,
               calibration: dict) -> np.ndarray:
    """Offline :class:`NoveltyGate`: (..., T) whether the top letter ``top`` (..., T)
    explains the motion after each sample (the same numbers as the gate, stepped)."""
    z, z0 = gains(loglik, filler, int(calibration["window"]))
    thr = np.array([-np.inf if v is None else v for v in calibration["threshold"]])
    thr0 = np.array([-np.inf if v is None else v for v in calibration["threshold_start"]])
    zt = np.take_along_axis(z, top[..., None], -1)[..., 0]
    z0t = np.take_along_axis(z0, top[..., None], -1)[..., 0]
    ok = (zt >= thr[top]) & (z0t >= thr0[top])
    ok[..., :START] = False
    return ok


def batch_filler(bank_params, x: np.ndarray, dof: float) -> np.ndarray:
    """Per-sample filler log-densities (..., T) of features ``x`` (..., T, D)."""
    from .online import LetterFilter

    f = LetterFilter(bank_params, dof=dof, engine="numpy")
    return filler_loglik(f.log_likelihoods(x))


class NoveltyGate:
    """Per-sample "is this motion in the bank?" for one session (see the module docstring).

    ``reset()`` before a letter; ``update(filter, x, step)`` after each ``filter.update(x)``
    returns whether the top letter explains the motion; :meth:`apply` returns the step with
    every posterior 0 while it does not. ``calibration``: :func:`calibrate_novelty`'s dict.
    """

    def __init__(self, calibration: dict):
        self.window = int(calibration["window"])
        # the open-set wait (:func:`with_min_progress`): known only once the top letter is
        # min_progress through its expected length (at the filter's tempo)
        self.min_progress = float(calibration.get("min_progress") or 0.0)
        lens = calibration.get("expected_lengths")
        self.expected_lengths = None if lens is None else np.asarray(lens, float)
        if self.min_progress > 0 and self.expected_lengths is None:
            raise ValueError("a novelty calibration with min_progress needs expected_lengths")
        nan = float("-inf")
        self.threshold = np.array([nan if v is None else v for v in calibration["threshold"]])
        self.threshold0 = np.array([nan if v is None else v
                                    for v in calibration["threshold_start"]])
        self.reset()

    def reset(self) -> None:
        self._ll: list[np.ndarray] = []
        self._filler: list[float] = [0.0]
        self.known = False

    def update(self, filt, x: np.ndarray, step: RecognitionStep) -> bool:
        f = float(filler_loglik(filt.log_likelihoods(np.asarray(x, float))))
        self._filler.append(self._filler[-1] + f)
        self._ll.append(np.asarray(step.log_likelihood, float))
        t = len(self._ll)
        top = int(step.top)
        if t <= START:  # sample index t - 1 < START, as in known_mask
            self.known = False
            return False
        z0 = (self._ll[-1][top] - self._filler[-1]) / t
        w = self.window
        z = z0 if t - 1 < w else (self._ll[-1][top] - self._ll[-1 - w][top]
                                  - (self._filler[-1] - self._filler[-1 - w])) / w
        self.known = bool(z >= self.threshold[top] and z0 >= self.threshold0[top])
        if self.known and self.min_progress > 0:
            tempo = float(getattr(filt, "tempo", 1.0))
            self.known = t * tempo / self.expected_lengths[top] >= self.min_progress
        return self.known

    def apply(self, step: RecognitionStep) -> RecognitionStep:
        if self.known:
            return step
        return step._replace(posterior=np.zeros_like(step.posterior))


def with_min_progress(calibration: dict, bank, min_progress: float | None) -> dict:
    """``calibration`` (:func:`calibrate_novelty`) with the open-set wait: the
    :class:`NoveltyGate` (so ``Remote(..., novelty=...)``) then also holds every posterior at 0
    until the top letter is ``min_progress`` through (:func:`progress_mask`; the expected
    lengths are ``bank``'s, scaled by the filter's tempo). None or 0: no wait."""
    out = dict(calibration)
    out["min_progress"] = None if not min_progress else float(min_progress)
    out["expected_lengths"] = [float(v) for v in bank.expected_lengths]
    return out


def progress_mask(top: np.ndarray, expected_lengths: np.ndarray,
                  min_progress: float) -> np.ndarray:
    """(..., T) whether the top letter ``top`` (..., T) is at least ``min_progress`` of the
    way through (samples seen over its expected length, ``bank.expected_lengths``).

    The open-set part of a commit: a letter outside the bank that begins like one in it
    (P like R, F like E) is indistinguishable from it until the two part; no statistic of the
    prefix can tell them apart before that, so a rule that must not commit to such a letter
    has to wait. ``min_progress`` is chosen without the test letters: by leave-letters-out
    cross-validation on the training letters (``teleseg bench writers``, study
    ``outofbank``), the smallest value at which the held-out training letters get at most
    1 % commits from a bank that lacks them.
    """
    top = np.asarray(top)
    t = np.arange(1, top.shape[-1] + 1)
    return t / np.asarray(expected_lengths, float)[top] >= float(min_progress)
