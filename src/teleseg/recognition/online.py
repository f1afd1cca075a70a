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

Cost
----
The forward variable over (state, remaining duration) is stored as a ring buffer laid out
``(Dmax, L·K)`` per sequence, with a lazy per-state scale: counting down is a moved index, not a
copy; an emission multiplies ``L·K`` scales, not ``L·K·Dmax`` entries. The ``O(L·K·Dmax)``
work per sample is one multiply-add (the segments that start now: every state's inflow times
its duration pmf, rotated to the ring's head) and one sum (the state masses), both running
along contiguous rows of ``L·K`` states, which is what makes them cheap in numpy. Every stored
entry is a true probability divided by its state's scale, so folding a scale that leaves a safe
range back into the entries can never overflow. Floors on the duration probabilities and on a
step's new segments keep subnormal numbers out of the ring (:data:`INFLOW_FLOOR`): on
2Dletters they had made the update a quarter slower. The numbers equal
:func:`teleseg.models.hsmm.online_step`'s for every letter that can still matter (tested; see
:data:`INFLOW_FLOOR` for an operator far slower than the durations allow).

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


GROWTH_CAP = 300.0
"""Largest log growth of a state's scale in one step (see :meth:`LetterFilter.update`)."""
GROWTH_MAX = float(np.exp(GROWTH_CAP))
SCALE_MIN, SCALE_MAX = 1e-250, 1e50
"""A scale outside this range is folded into its state's stored entries, and with it every
scale outside ``FOLD_MIN..FOLD_MAX``. Below: the next division (entries up to 1/scale) could
overflow. Above: see :data:`INFLOW_FLOOR`."""
FOLD_MIN, FOLD_MAX = 1e-30, 1e10
"""The scales of unlikely states fall steadily, and each fold is one gather and scatter:
folding the ones on their way together makes folds several times rarer (on 2Dletters from
90 % of the noisy sensor's steps to 23 %)."""

FLUSH = 1e-300
"""A folded entry below this (of its letter's probability) is stored as zero."""
PMF_FLOOR = 1e-150
INFLOW_FLOOR = 1e-150
"""Duration probabilities below :data:`PMF_FLOOR`, and a step's new segments whose stored
inflow (inflow / scale) is below this, are zero. Their products are then 0 or at least 1e-300,
so the multiply-add over the whole ring never makes a subnormal number (below 2.2e-308), on
which x86 arithmetic is slow: without the floors 99 % of the steps on 2Dletters held some,
and the sum over the ring took 2.7 times as long as over the same ring flushed. What they drop: a
duration of probability below 1e-150 (the exact filter's floor is 1e-300), and new segments
worth (scales being at most :data:`SCALE_MAX`) less than 1e-100 of their letter's
probability. At the demonstrations' speed, and with an operator at 0.8x or 1.25x of it on the
sharpest durations (tested), no likelihood of a letter near the top changes. It shows only
where every path of a letter needs durations far out in their tails: an operator at 0.7x on
durations sharpened to 1/8 (spreads of half a sample; before the tempo adaptation has seen a
letter) got up to 0.19 nats off on the top letter in one measured case, its ranking unchanged;
at 0.5x the exact likelihoods are themselves sums of terms below 1e-300, and every
finite-precision variant tried (the one without floors too) is 100 nats or more off."""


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
    """Online HSMM filter over all letters of a bank at once.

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
    batch_shape : tuple, optional; filter that many sequences side by side (offline evaluation)

    Use ``reset()`` before a new letter, ``update(x)`` with each feature vector ``x`` of shape
    ``batch_shape + (D,)``.
    """

    def __init__(self, params: hsmm.HSMMParams, prior: np.ndarray | None = None,
                 noise: SensorNoise | None = None, batch_shape: tuple[int, ...] = (),
                 temperature: float = 1.0, dof: float = np.inf):
        if not (np.isfinite(temperature) and temperature > 0):
            raise ValueError(f"temperature must be a positive number, got {temperature}")
        self.temperature = float(temperature)
        if not dof > 0:
            raise ValueError(f"dof must be a positive number or inf, got {dof}")
        self.dof = float(dof)
        self._gaussian = bool(np.isinf(self.dof))
        L, K, D = params.means.shape
        self.n_letters, self.n_states, self.n_features = L, K, D
        covs = params.covs
        if noise is not None:
            v = np.asarray(noise.variances, dtype=float)
            if v.shape != (D,):
                raise ValueError(f"sensor noise has {v.shape} variances, the bank {D} features")
            covs = covs + np.diag(v)
        inv_chol, log_det = precision_cholesky(covs)
        # y = W x - W mu with W = c inv(L): one (L*K*D, D) matrix-vector product per sample;
        # c folds in what the density does with the squared distance m = |y|² / c²
        # (Gaussian: m / 2; Student-t: m / ν), one operation less per sample
        c = np.sqrt(0.5) if self._gaussian else 1.0 / np.sqrt(self.dof)
        W = c * inv_chol
        self._WT = np.ascontiguousarray(W.reshape(L * K * D, D).T)  # (D, L*K*D)
        self._Wmu = np.einsum("lkij,lkj->lki", W, params.means).reshape(L * K * D)
        if self._gaussian:
            self._const = -0.5 * (D * LOG_2PI + log_det)  # (L, K)
        else:
            self._const = student_t_constant(self.dof, D, log_det)
            self._t_power = -0.5 * (self.dof + D)
        self._ones_d = np.ones(D)
        prior = np.full(L, 1.0 / L) if prior is None else np.asarray(prior, dtype=float)
        if prior.shape != (L,) or np.any(prior < 0) or not np.isclose(prior.sum(), 1.0):
            raise ValueError(f"prior must be a distribution over the {L} letters")
        with np.errstate(divide="ignore"):
            self._log_prior = np.log(prior)
        # a uniform prior shifts every letter alike: the posterior does without it
        self._uniform = bool(np.all(prior == prior[0]))
        A = params.transition_matrix
        self._A = A
        chain = np.eye(K, k=1)
        chain[-1, -1] = 1.0
        self._chain = bool(np.all(A == chain))
        self.batch_shape = tuple(batch_shape)
        pmf = params.duration_pmf  # (L, K, Dmax), [d - 1] = p(d)
        self._dmax = pmf.shape[-1]
        # (2 Dmax, L*K): duration pmf twice, so the ring's rotation is a contiguous block of
        # rows, not a copy
        self._lk = L * K
        self._n_seq = int(np.prod(self.batch_shape, dtype=int))
        self._ones_dmax = np.ones(self._dmax)
        pmf2 = np.concatenate([pmf, pmf], -1).reshape(L * K, 2 * self._dmax).T
        self._pmf2 = np.ascontiguousarray(np.where(pmf2 < PMF_FLOOR, 0.0, pmf2))
        pi = np.asarray(params.initial_probs, dtype=float)
        self._pi = np.where(pi < INFLOW_FLOOR, 0.0, pi)  # the first step's inflow, floored
        self._tmp = np.empty((self._n_seq, self._dmax, self._lk))  # the inflow of one step
        self.tempo = 1.0  # the operator tempo the models are for (from_bank sets it)
        self.reset()

    @classmethod
    def from_bank(cls, bank, noise: SensorNoise | None = None,
                  batch_shape: tuple[int, ...] = (), prior: np.ndarray | None = None,
                  tempo: float = 1.0) -> LetterFilter:
        """The filter a bank's calibration asks for: its temperature, emission degrees of
        freedom and duration spreads (``bank.recognition_hsmm()``), for an operator who draws
        ``tempo`` times as fast as the demonstrations (see :mod:`teleseg.recognition.tempo`)."""
        f = cls(bank.recognition_hsmm(tempo=tempo), prior, noise, batch_shape=batch_shape,
                temperature=bank.temperature, dof=bank.dof)
        f.tempo = float(tempo)
        return f

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the current letter; the next sample is the first of a new one."""
        shape = self.batch_shape + (self.n_letters, self.n_states)
        # ring[n, i, l * K + k] for sequence n: remaining duration r at slot
        # i = (head + r - 1) % Dmax, divided by the state's scale; the states are the
        # contiguous axis, so that a step's work runs along rows of L*K entries
        self._ring = np.zeros((self._n_seq, self._dmax, self._lk))
        self._head = 0
        self._scale = np.ones(shape)
        self._mass = np.zeros(shape)
        self._inflow = np.zeros(shape)  # the chain's inflow of one step (see _step)
        self.loglik = np.zeros(self.batch_shape + (self.n_letters,))
        self._any_dead = False  # the prior sums to one: some letter is alive until a step
        self.t = 0

    def state_probs(self) -> np.ndarray:
        """p(z_t | ξ_1..t, letter), shape (..., L, K)."""
        return self._mass

    def alpha(self) -> np.ndarray:
        """The normalized forward variable (..., L, K, Dmax) in the layout of
        :mod:`teleseg.models.hsmm` (``[..., r - 1]``: remaining duration r), for synthesis."""
        ring = np.roll(self._ring, -self._head, axis=1)  # (n, Dmax, L*K), r - 1 along axis 1
        ring = np.moveaxis(ring, 1, -1).reshape(self._scale.shape + (self._dmax,))
        return ring * self._scale[..., None]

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

    def update(self, x: np.ndarray) -> RecognitionStep:
        """Take one feature vector per sequence, shape ``batch_shape + (D,)``."""
        x = np.asarray(x, dtype=float)
        if x.shape != self.batch_shape + (self.n_features,):
            raise ValueError(f"sample has shape {x.shape}, expected "
                             f"{self.batch_shape + (self.n_features,)}")
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ll = self.log_likelihoods(x)
            if not np.isfinite(ll.sum()):  # one reduction: finite iff every term is
                if not np.isfinite(x.sum()):
                    raise ValueError("sample contains NaN or inf")
                raise ValueError(f"sample {x.tolist()} is so far from every state of every "
                                 f"letter that its likelihood underflows; refused, the filter "
                                 f"is unchanged")
            self._step(ll)
        return self.result()

    def _step(self, ll: np.ndarray) -> None:
        D = self._dmax
        ring = self._ring  # (n, Dmax, L*K)
        shape = self._scale.shape  # batch + (L, K)
        if self.t == 0:  # the ring, head and scales are as reset() left them
            h = 0
            coef = np.broadcast_to(self._pi, shape)
        else:
            h = self._head
            ended = self._scale * ring[:, h].reshape(shape)  # segments that ended at t - 1
            ring[:, h] = 0.0  # this slot now holds remaining duration Dmax
            h = (h + 1) % D
            self._head = h
            if self._chain:  # left-to-right: the next state, and the last re-enters itself
                inflow = self._inflow
                inflow[..., 1:] = ended[..., :-1]
                inflow[..., 0] = 0.0  # (with one state, also the last one's column)
                inflow[..., -1] += ended[..., -1]
            else:
                inflow = np.einsum("...lk,lkj->...lj", ended, self._A)
            coef = inflow / self._scale
            coef[coef < INFLOW_FLOOR] = 0.0  # see INFLOW_FLOOR
        # segments starting now, with their duration distributions: row i of the pmf block
        # (rotated to the head) times every state's inflow, one multiply-add along rows
        tmp = self._tmp
        np.multiply(coef.reshape(self._n_seq, 1, self._lk), self._pmf2[D - h:2 * D - h],
                    out=tmp)
        ring += tmp
        # predicted p(z_t = k | ξ_1..t-1); the sums over remaining durations as one product
        colsum = (self._ones_dmax @ ring).reshape(shape)
        mass = colsum * self._scale
        # emission: per-state factors, shifted so that the largest used one is finite
        lp = np.log(mass) + ll
        m = lp.max(-1, keepdims=True)
        log_factor = np.minimum(ll - m, hsmm.LOG_FACTOR_CAP)
        alive = mass > 0.0
        dead = ~alive
        factor = np.exp(log_factor)
        mass *= factor
        total = mass.sum(-1, keepdims=True)
        if not total.min() > 0.0:  # a letter none of whose states can hold the sample
            self._any_dead = True
            gone = ~(total > 0.0)  # (..., L, 1): such letters
            total = np.where(gone, 1.0, total)
            m = np.where(gone, -np.inf, m)
        self._mass = mass / total
        log_total = np.log(total)
        self.loglik = self.loglik + (log_total + m)[..., 0]
        # scale *= factor / total, clipped at exp(GROWTH_CAP): only a state that held less
        # than exp(-GROWTH_CAP) of its letter's probability can need more (it stays at zero in
        # effect); a state with no probability keeps its scale (entries all zero)
        growth = np.minimum(factor / total, GROWTH_MAX)
        np.copyto(growth, 1.0, where=dead)
        s = self._scale
        s *= growth
        self.t += 1
        # keep scales in SCALE_MIN..SCALE_MAX; stored entries are true probabilities (<= 1)
        # / scale, so folding a scale into them cannot overflow
        # a state whose predicted mass underflowed to zero while it still holds entries may
        # hold subnormal ones: they are cleared with the folds (see FLUSH); a state whose
        # entries are all zero (its segments all ended) has nothing to clear
        zombie = (colsum > 0.0) & dead
        if s.min() < SCALE_MIN or s.max() > SCALE_MAX or zombie.any():
            sf = s.reshape(-1)
            z = zombie.reshape(self._n_seq, self._lk)
            s2 = sf.reshape(self._n_seq, self._lk)
            # the sequences where a fold is due (each sequence folds as it would alone, so
            # side-by-side filtering gives the numbers of one at a time)
            due = ((s2 < SCALE_MIN) | (s2 > SCALE_MAX) | z).any(-1, keepdims=True)
            bad = np.flatnonzero(((s2 < FOLD_MIN) | (s2 > FOLD_MAX) | z) & due)
            n, j = np.divmod(bad, self._lk)
            col = ring[n, :, j] * sf[bad, None]  # true probabilities now, <= 1
            col[col < FLUSH] = 0.0
            ring[n, :, j] = col
            sf[bad] = 1.0
        # a state with no probability restarts at scale 1: its entries are zero (or were just
        # folded), and a new inflow divided by an old extreme scale could underflow
        np.copyto(s, 1.0, where=dead)

    def result(self) -> RecognitionStep:
        lp = self.loglik / self.temperature
        if not self._uniform:
            lp += self._log_prior
        best = lp.max(-1, keepdims=True)
        if self._any_dead:  # a sequence whose letters all died has best = -inf
            best = np.where(np.isfinite(best), best, 0.0)
        post = np.exp(lp - best)
        post /= post.sum(-1, keepdims=True)
        # self.loglik is a new array every step, so handing it out is safe
        return RecognitionStep(post, self.loglik, lp.argmax(-1), self._mass.argmax(-1))


class BatchRecognition(NamedTuple):
    """Per-sample recognition over whole sequences (offline evaluation)."""

    posterior: np.ndarray  # (..., T, L)
    log_likelihood: np.ndarray  # (..., T, L)
    state: np.ndarray  # (..., T, L)


BATCH_CHUNK = 26
"""Sequences :func:`recognize_batch` filters side by side: a chunk's ring (26 x Dmax x L·K
entries, about 6 MB on 2Dletters) stays in cache; 104 sequences at once run 1.5x slower here."""


def recognize_batch(params: hsmm.HSMMParams, x: np.ndarray, prior=None,
                    noise: SensorNoise | None = None,
                    temperature: float = 1.0, dof: float = np.inf) -> BatchRecognition:
    """Run :class:`LetterFilter` over sequences ``x`` (..., T, D); row t is what the online
    filter reports after sample t (the same code path, so the same numbers)."""
    x = np.asarray(x, dtype=float)
    if x.ndim < 2:
        raise ValueError(f"sequences must have shape (..., T, D), got {x.shape}")
    batch, (T, D) = x.shape[:-2], x.shape[-2:]
    n = int(np.prod(batch, dtype=int))
    flat = x.reshape((n, T, D))
    # one filter checks the arguments, whatever the batch (also an empty one)
    f = LetterFilter(params, prior, noise, batch_shape=(min(n, BATCH_CHUNK),),
                     temperature=temperature, dof=dof)
    L = f.n_letters
    post = np.empty((n, T, L))
    ll = np.empty_like(post)
    st = np.empty((n, T, L), dtype=np.intp)
    for lo in range(0, n, BATCH_CHUNK):
        hi = min(lo + BATCH_CHUNK, n)
        if hi - lo != f.batch_shape[0]:
            f = LetterFilter(params, prior, noise, batch_shape=(hi - lo,),
                             temperature=temperature, dof=dof)
        f.reset()
        for t in range(T):
            r = f.update(flat[lo:hi, t, :])
            post[lo:hi, t], ll[lo:hi, t], st[lo:hi, t] = r.posterior, r.log_likelihood, r.state
    shape = batch + (T, L)
    return BatchRecognition(post.reshape(shape), ll.reshape(shape), st.reshape(shape))
