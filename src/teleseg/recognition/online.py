"""Online letter recognition: every letter's HSMM filtered at once, one sample at a time.

Why the prefix likelihood separates letters
-------------------------------------------
Eq. (10) normalizes each model's forward variable by its own sum, ``h_t,i = α_t,i / Σ_k α_t,k``:
that is a distribution over *that letter's states* and sums to one for every letter, however
badly the letter explains the samples. Comparing letters needs what that normalization throws
away: the sum itself, ``Σ_k α_t,k = p(ξ_1..t | letter)``, the likelihood of the prefix under the
letter's model. Bayes' rule with a prior over letters turns the 26 prefix likelihoods into the
posterior ``P(letter | ξ_1..t)``; its argmax is the recognized letter (eq. 13, read with the
prefix likelihood in place of ``h``). The filter keeps the normalized forward variable per
letter (so nothing underflows) and accumulates the log of each step's normalizer, which is
exactly ``log p(ξ_1..t | letter)``.

The engine
----------
:mod:`teleseg.recognition.engine` filters every letter's HSMM over (state, *elapsed*
duration), with nothing dropped: its log-likelihoods equal the log-space and brute-force
oracles of :mod:`teleseg.models.hsmm` to double precision at any operator tempo and duration
sharpness (tested), and a compiled kernel (the ``fast`` extra, numba) visits only the
entries each state holds. Sessions are filtered side by side (``batch_shape``), each reset
and updated on its own (``sessions=``): a server's many operators in one call.

Robust emissions
----------------
Eight demonstrations per letter tell a state's spread only roughly, and a new operator's motion
strays further from some state than any of them did. Under a Gaussian emission a sample ``m``
Mahalanobis units away costs ``m/2`` nats, so a few stray samples outvote the rest of the
prefix. With ``dof`` = ν finite the emissions are multivariate Student-t with the states'
covariances as scale matrices: the cost grows as ``(ν + D)/2 · log(1 + m/ν)``, the log of the
distance. The Cloud picks ν by cross-validation, with the temperature and the duration spreads
(:func:`teleseg.recognition.calibrate.calibrate_temperature`); ``dof = inf`` is the Gaussian.
:meth:`LetterFilter.from_bank` builds the filter a bank's calibration asks for.

Sensor noise
------------
The Remote knows its own sensor. Adding the sensor's noise covariance to every state's emission
covariance (``Σ_k + Σ_noise``) is the exact likelihood of a noisy sample under a Gaussian state
with Gaussian noise, and a good approximation for other zero-mean noise of the same covariance
(uniform noise: variance ``a²/3`` for ``U(-a, a)``). With a finite ``dof`` the noise is added
to the scale matrices in the same way (an approximation: a Student-t plus noise is not a
Student-t).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..models import hsmm
from ..models.gaussian import LOG_2PI, precision_cholesky, student_t_constant
from .engine import NumbaEngine, NumpyEngine, alpha_from_log_beta, default_engine


@dataclass(frozen=True)
class SensorNoise:
    """Per-feature noise variances of the operator-side sensor, shape (D,)."""

    variances: np.ndarray

    @classmethod
    def uniform(cls, kinds, n_dims: int = 2, pos: float = 0.0, vel: float = 0.0,
                acc: float = 0.0) -> SensorNoise:
        """Noise ``U(-a, a)`` per feature kind, ``a`` in cm, cm/s, cm/s²: variance ``a²/3``."""
        half = {"pos": pos, "vel": vel, "acc": acc}
        return cls(np.repeat([half[k] ** 2 / 3.0 for k in kinds], n_dims))

    @property
    def half_widths(self) -> np.ndarray:
        """``a`` of the uniform noise ``U(-a, a)`` with these variances, shape (D,)."""
        return np.sqrt(3.0 * self.variances)


class RecognitionStep(NamedTuple):
    """What the Remote knows after a sample (arrays over a leading batch of sequences, if any)."""

    posterior: np.ndarray
    """(..., L) P(letter | ξ_1..t)."""
    log_likelihood: np.ndarray
    """(..., L) log p(ξ_1..t | letter), the prefix log-likelihoods."""
    top: np.ndarray
    """(...) index of the most likely letter (eq. 13)."""
    state: np.ndarray
    """(..., L) most likely HSMM state of every letter, p(z_t | ξ_1..t, letter) argmax."""


class LetterFilter:
    """Online HSMM filter over all letters of a bank at once, for one or many sessions.

    Parameters
    ----------
    params : HSMMParams with arrays (L, K, ...), e.g. ``bank.recognition_hsmm()`` (or use
        :meth:`from_bank`)
    prior : array (L,), prior over letters (default uniform)
    noise : SensorNoise, optional; added to every emission covariance
    temperature : float
        The posterior is ``softmax(log p(ξ_1..t | letter) / temperature + log prior)``.
        Successive samples of a smooth motion are far from independent, so the raw product
        of their likelihoods is wildly overconfident; the Cloud calibrates ``temperature``
        by cross-validation (:func:`teleseg.recognition.calibrate.calibrate_temperature`).
        It changes the confidence, never the ranking of letters or the log-likelihoods.
    dof : float
        Degrees of freedom of Student-t emissions (see "Robust emissions" above); ``inf``, the
        default, is the Gaussian of the models.
    batch_shape : tuple, optional; filter that many sessions side by side (offline
        evaluation, or a server's operators)
    engine : ``"numba"`` or ``"numpy"`` (default :func:`~teleseg.recognition.engine.
        default_engine`: numba where it is installed); the same numbers either way.

    Use ``reset()`` before a new letter, ``update(x)`` with each feature vector ``x`` of shape
    ``batch_shape + (D,)``. With a 1-d ``batch_shape`` (n sessions), ``reset(sessions)`` and
    ``update(x, sessions)`` (``x`` of shape (len(sessions), D)) touch only those sessions.
    ``params`` is the model the filter's state belongs to: ``params[i]`` (equal to
    ``bank.letter_hsmm(label, tempo=f.tempo, duration_scale=bank.duration_scale)`` for a
    filter :meth:`from_bank`) is what :meth:`alpha` is to be synthesized with.
    """

    def __init__(self, params: hsmm.HSMMParams, prior: np.ndarray | None = None,
                 noise: SensorNoise | None = None, batch_shape: tuple[int, ...] = (),
                 temperature: float = 1.0, dof: float = np.inf, engine: str | None = None):
        if not (np.isfinite(temperature) and temperature > 0):
            raise ValueError(f"temperature must be a positive number, got {temperature}")
        self.temperature = float(temperature)
        if not dof > 0:
            raise ValueError(f"dof must be a positive number or inf, got {dof}")
        self.dof = float(dof)
        self._gaussian = bool(np.isinf(self.dof))
        L, K, D = params.means.shape
        self.n_letters, self.n_states, self.n_features = L, K, D
        self.params = params
        self.noise = noise
        covs = params.covs
        if noise is not None:
            v = np.asarray(noise.variances, dtype=float)
            if v.shape != (D,):
                raise ValueError(f"sensor noise has {v.shape} variances, the bank {D} features")
            covs = covs + np.diag(v)
        inv_chol, log_det = precision_cholesky(covs)
        # y = W x - W mu with W = c inv(L); c folds in what the density does with the squared
        # distance m = |y|² / c² (Gaussian: m / 2; Student-t: m / ν)
        c = np.sqrt(0.5) if self._gaussian else 1.0 / np.sqrt(self.dof)
        W = np.tril(c * inv_chol)  # inv(L) is lower-triangular (solve leaves round-off above)
        self._W = np.ascontiguousarray(W.reshape(L * K, D, D))
        self._WT = np.ascontiguousarray(W.reshape(L * K * D, D).T)  # (D, L*K*D)
        Wmu = np.einsum("lkij,lkj->lki", W, params.means)
        self._Wmu2 = np.ascontiguousarray(Wmu.reshape(L * K, D))
        self._Wmu = Wmu.reshape(L * K * D)
        if self._gaussian:
            self._const = -0.5 * (D * LOG_2PI + log_det)  # (L, K)
            self._t_power = 0.0
        else:
            self._const = student_t_constant(self.dof, D, log_det)
            self._t_power = -0.5 * (self.dof + D)
        # the compiled engine's emissions: by matrix entry across all states (see _fast)
        self._emission = (np.ascontiguousarray(self._W.transpose(1, 2, 0)),
                          np.ascontiguousarray(self._Wmu2.T),
                          np.ascontiguousarray(self._const.reshape(L * K)), self._gaussian,
                          float(self._t_power))
        self._ones_d = np.ones(D)
        prior = np.full(L, 1.0 / L) if prior is None else np.asarray(prior, dtype=float)
        if prior.shape != (L,) or np.any(prior < 0) or not np.isclose(prior.sum(), 1.0):
            raise ValueError(f"prior must be a distribution over the {L} letters")
        with np.errstate(divide="ignore"):
            self._log_prior = np.log(prior)
        # a uniform prior shifts every letter alike: the posterior does without it
        self._uniform = bool(np.all(prior == prior[0]))
        self.batch_shape = tuple(int(b) for b in batch_shape)
        self._n_seq = int(np.prod(self.batch_shape, dtype=int))
        self.engine = default_engine() if engine is None else engine
        if self.engine == "numba":
            self._engine = NumbaEngine(params, self._n_seq)
            self._engine.pack_emission(self._emission, self._log_prior, self._uniform)
            self._engine.warm(D, one=not self.batch_shape)
        elif self.engine == "numpy":
            self._engine = NumpyEngine(params, self._n_seq)
        else:
            raise ValueError(f"engine must be numba or numpy, got {engine!r}")
        self._ll = np.empty((self._n_seq, L * K))
        self._all = np.arange(self._n_seq)
        self._want = self.batch_shape + (D,)
        # one session on the compiled engine (the Remote): a short path (see update())
        one = self.engine == "numba" and not self.batch_shape and self._n_seq
        self._step1 = self._engine.stepper(RecognitionStep) if one else None
        self.tempo = 1.0  # the operator tempo the models are for (from_bank sets it)
        self.reset()

    @classmethod
    def from_bank(cls, bank, noise: SensorNoise | None = None,
                  batch_shape: tuple[int, ...] = (), prior: np.ndarray | None = None,
                  tempo: float = 1.0, engine: str | None = None) -> LetterFilter:
        """The filter a bank's calibration asks for: its temperature, emission degrees of
        freedom and duration spreads (``bank.recognition_hsmm()``), for an operator who draws
        ``tempo`` times as fast as the demonstrations (see :mod:`teleseg.recognition.tempo`)."""
        f = cls(bank.recognition_hsmm(tempo=tempo), prior, noise, batch_shape=batch_shape,
                temperature=bank.temperature, dof=bank.dof, engine=engine)
        f.tempo = float(tempo)
        return f

    # ------------------------------------------------------------------ state
    def _sessions(self, sessions) -> np.ndarray:
        if sessions is None:
            return self._all
        if len(self.batch_shape) != 1:
            raise ValueError(f"sessions= needs a filter over a 1-d batch of sessions, this one "
                             f"has batch_shape {self.batch_shape}")
        idx = np.asarray(sessions)
        if idx.dtype == bool:
            if idx.shape != self.batch_shape:
                raise ValueError(f"a session mask must have shape {self.batch_shape}")
            idx = np.flatnonzero(idx)
        idx = idx.astype(np.int64, copy=False).reshape(-1)
        n = self._n_seq
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"sessions must be indices below {n}, got {idx.tolist()}")
        if np.unique(idx).size != idx.size:
            raise ValueError("each session may appear once in one update")
        return idx

    def reset(self, sessions=None) -> None:
        """Forget the current letter (of every session, or of ``sessions``); the next sample
        is the first of a new one."""
        idx = self._sessions(sessions)
        self._engine.reset(idx)

    @property
    def t(self):
        """Samples of the current letter seen so far (an array over a batch of sessions)."""
        if not self.batch_shape:  # one session (the Recognizer asks at every sample)
            return int(self._engine.t[0])
        return self._engine.t.reshape(self.batch_shape).copy()

    def state_probs(self) -> np.ndarray:
        """p(z_t | ξ_1..t, letter), shape (..., L, K)."""
        return self._engine.probs.reshape(self.batch_shape + (self.n_letters, self.n_states)).copy()

    def log_beta(self) -> np.ndarray:
        """The engine's state: log p(z_t = k, lasted e samples | ξ_1..t, letter), shape
        (..., L, K, Dmax), index ``e - 1``."""
        return self._engine.log_beta.reshape(self.batch_shape + self._engine.shape)

    def alpha(self) -> np.ndarray:
        """The normalized forward variable (..., L, K, Dmax) in the layout of
        :mod:`teleseg.models.hsmm` (``[..., r - 1]``: remaining duration r) under
        :attr:`params`, for synthesis (``synthesize(f.params[i], f.alpha()[i], ...)``)."""
        return alpha_from_log_beta(self.log_beta(), self.params.duration_pmf)

    # ------------------------------------------------------------------ step
    def log_likelihoods(self, x: np.ndarray) -> np.ndarray:
        """Emission log-densities of a sample under every letter's states, (..., L, K)."""
        L, K, D = self.n_letters, self.n_states, self.n_features
        y = x @ self._WT  # (..., L*K*D): whitened (and scaled) distance to every state
        y -= self._Wmu
        y *= y
        m = (y.reshape(x.shape[:-1] + (L * K, D)) @ self._ones_d).reshape(x.shape[:-1] + (L, K))
        if self._gaussian:  # m is half the squared Mahalanobis distance
            return self._const - m
        return self._const + self._t_power * np.log1p(m)  # m = distance² / ν

    def update(self, x: np.ndarray, sessions=None) -> RecognitionStep:
        """Take one feature vector per session, shape ``batch_shape + (D,)``, or, with
        ``sessions`` (indices or a mask over a 1-d batch), ``(len(sessions), D)`` for those
        sessions only; returns what they know now (for ``sessions``: their rows)."""
        if sessions is None and self._step1 is not None:
            # one session on the compiled engine (the Remote): the same kernel, one call that
            # takes x as it is if it is a writeable C-contiguous float vector of D features
            # (else 3: then a copy that is, one, if the shape is right; the general path
            # below raises what is wrong)
            out = self._step1(x, self.temperature)
            if type(out) is not int:
                return out
            if out == 3:
                x = np.array(x, dtype=float)  # fresh: writeable, C-contiguous
                if x.shape == self._want:
                    out = self._step1(x, self.temperature)
                    if type(out) is not int:
                        return out
            if out == 0:
                self._refuse(x, x)
        x = np.asarray(x, dtype=float)
        idx = self._sessions(sessions)
        want = self._want if sessions is None else (idx.size, self.n_features)
        if x.shape != want:
            raise ValueError(f"sample has shape {x.shape}, expected {want}")
        flat = x.reshape(idx.size, self.n_features)
        if not flat.flags.c_contiguous:
            flat = np.ascontiguousarray(flat)
        if self.engine == "numba":
            out = self._engine.update(flat, idx, self.temperature)
            if out is None:
                self._refuse(x, flat)
            post, ll, top, state = out
            if sessions is None:
                if not self.batch_shape:  # one session: its row
                    return RecognitionStep(post[0], ll[0], top[0], state[0])
                shape = self.batch_shape
                return RecognitionStep(post.reshape(shape + (-1,)), ll.reshape(shape + (-1,)),
                                       top.reshape(shape), state.reshape(shape + (-1,)))
            return RecognitionStep(post, ll, top, state)
        ll = self._ll[:idx.size]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ll[:] = self.log_likelihoods(flat).reshape(idx.size, -1)
        if not np.isfinite(ll.sum()):
            self._refuse(x, flat)
        self._engine.step(ll.reshape(idx.size, self.n_letters, self.n_states), idx)
        eng = self._engine.loglik
        if sessions is None:
            return self.result()
        return self._result(eng[idx], self._engine.probs[idx])

    @staticmethod
    def _refuse(x, flat):
        """A sample is refused before any state changes."""
        if not np.isfinite(flat.sum()):
            raise ValueError("sample contains NaN or inf")
        raise ValueError(f"sample {x.tolist()} is so far from every state of every "
                         f"letter that its likelihood underflows; refused, the filter "
                         f"is unchanged")

    @property
    def loglik(self) -> np.ndarray:
        """log p(ξ_1..t | letter), shape (..., L)."""
        return self._engine.loglik.reshape(self.batch_shape + (self.n_letters,)).copy()

    def result(self, sessions=None) -> RecognitionStep:
        """What the filter knows now (of every session, or of ``sessions``)."""
        if sessions is None:
            return self._result(self.loglik, self.state_probs())
        idx = self._sessions(sessions)
        return self._result(self._engine.loglik[idx], self._engine.probs[idx])

    def _result(self, loglik: np.ndarray, probs: np.ndarray) -> RecognitionStep:
        lp = loglik / self.temperature
        if not self._uniform:
            lp = lp + self._log_prior
        best = lp.max(-1, keepdims=True)
        best = np.where(np.isfinite(best), best, 0.0)  # all its letters dead: -inf
        post = np.exp(lp - best)
        post /= post.sum(-1, keepdims=True)
        probs = probs.reshape(loglik.shape + (self.n_states,))
        return RecognitionStep(post, loglik.copy(), lp.argmax(-1), probs.argmax(-1))


class BatchRecognition(NamedTuple):
    """Per-sample recognition over whole sequences (offline evaluation)."""

    posterior: np.ndarray  # (..., T, L)
    log_likelihood: np.ndarray  # (..., T, L)
    state: np.ndarray  # (..., T, L)


BATCH_CHUNK = 64
"""Sequences :func:`recognize_batch` filters in one call (the compiled engine runs each
sequence to its end before the next: a chunk bounds the memory, 64 x L·K x Dmax doubles,
about 15 MB on 2Dletters)."""


def emission_log_likelihoods(f: LetterFilter, x: np.ndarray) -> np.ndarray:
    """The emission log-densities filter ``f`` multiplies in, of samples ``x`` (..., D): shape
    (..., L·K), computed as ``f.update`` computes them (so the same numbers)."""
    x = np.asarray(x, dtype=float)
    flat = np.ascontiguousarray(x.reshape(-1, f.n_features))
    L, K = f.n_letters, f.n_states
    if f.engine == "numba":
        from . import _fast

        em = np.empty((flat.shape[0], L * K))
        ok = _fast.emissions(flat, *f._emission, em)
    else:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            em = f.log_likelihoods(flat).reshape(flat.shape[0], L * K)
        ok = bool(np.isfinite(em).all())
    if not ok:
        bad = int(np.flatnonzero(~np.isfinite(em).all(-1))[0])
        f._refuse(flat[bad], flat[bad:bad + 1])
    return em.reshape(x.shape[:-1] + (L * K,))


def filter_emissions(params: hsmm.HSMMParams, em: np.ndarray, engine: str | None = None,
                     want_state: bool = False):
    """Every prefix's log-likelihood under every letter, (n, T, L), of sequences given by
    their emission log-densities ``em`` (n, T, L·K) (:func:`emission_log_likelihoods`), and
    every letter's most likely state (n, T, L) if ``want_state`` (else None): the online
    filter's numbers. The compiled engine takes whole sequences in one call; emissions
    computed once serve every duration model of the same states (the calibration's grid)."""
    em = np.asarray(em, dtype=float)
    n, T, LK = em.shape
    L, K = params.means.shape[:2]
    ll = np.empty((n, T, L))
    st = np.empty((n, T, L), dtype=np.intp) if want_state else None
    engine = default_engine() if engine is None else engine
    if n == 0:
        return ll, st
    for lo in range(0, n, BATCH_CHUNK):
        hi = min(lo + BATCH_CHUNK, n)
        if engine == "numba":
            if lo == 0:
                eng = NumbaEngine(params, min(n, BATCH_CHUNK))
            a, b = eng.run(em[lo:hi], want_state)
            ll[lo:hi] = a
            if want_state:
                st[lo:hi] = b
            continue
        eng = NumpyEngine(params, hi - lo)
        idx = np.arange(hi - lo)
        for t in range(T):
            eng.step(em[lo:hi, t].reshape(hi - lo, L, K), idx)
            ll[lo:hi, t] = eng.loglik
            if want_state:
                st[lo:hi, t] = eng.probs.argmax(-1)
    return ll, st


def recognize_batch(params: hsmm.HSMMParams, x: np.ndarray, prior=None,
                    noise: SensorNoise | None = None,
                    temperature: float = 1.0, dof: float = np.inf,
                    engine: str | None = None) -> BatchRecognition:
    """Run :class:`LetterFilter` over sequences ``x`` (..., T, D); row t is what the online
    filter reports after sample t (the same kernel, so the same numbers)."""
    x = np.asarray(x, dtype=float)
    if x.ndim < 2:
        raise ValueError(f"sequences must have shape (..., T, D), got {x.shape}")
    batch, (T, D) = x.shape[:-2], x.shape[-2:]
    n = int(np.prod(batch, dtype=int))
    # one filter checks the arguments, whatever the batch (also an empty one)
    f = LetterFilter(params, prior, noise, temperature=temperature, dof=dof, engine=engine)
    L = f.n_letters
    if D != f.n_features:
        raise ValueError(f"sequences have {D} features, the models {f.n_features}")
    if n == 0 or T == 0:
        empty = np.empty(batch + (T, L))
        return BatchRecognition(empty, empty.copy(), np.empty(batch + (T, L), dtype=np.intp))
    em = emission_log_likelihoods(f, x.reshape((n, T, D)))
    ll, st = filter_emissions(f.params, em, f.engine, want_state=True)
    lp = ll / f.temperature
    if not f._uniform:
        lp = lp + f._log_prior
    best = lp.max(-1, keepdims=True)
    best = np.where(np.isfinite(best), best, 0.0)
    with np.errstate(invalid="ignore"):
        post = np.exp(lp - best)
    post /= post.sum(-1, keepdims=True)
    shape = batch + (T, L)
    return BatchRecognition(post.reshape(shape), ll.reshape(shape), st.reshape(shape))
