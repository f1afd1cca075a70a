"""Adapting the bank to an operator it has never seen: in space, and from a few recordings.

Where a letter starts does not matter
-------------------------------------
The bank's models are in the demonstrators' canvas coordinates: a letter drawn 3 cm to the
left is, to them, a different motion. :func:`relative_bank` moves every letter's models so that
the letter starts at the origin (its states' position means minus the mean start of its
training demonstrations, ``bank.data["starts"]``; a bank without them uses its first state's
mean), and the operator's positions are taken relative to where the pen went down
(:func:`to_relative`): within a letter, the start position no longer matters. This is the
per-letter offset of the issue: letter ``l``'s model sees ``x - p0 + s_l``.

A shared affine map, from the letters the operator finished (MLLR)
------------------------------------------------------------------
Size, aspect, slant and rotation of a hand are the same for all its letters. As speaker
adaptation does for speech models (maximum likelihood linear regression), one 2x2 map ``A`` is
shared by all letter models: the operator's motion relative to its start is ``A`` times the
model's (positions and velocities alike). :class:`SpaceTracker` keeps the operator's last
letters (their features and the letter recognized at pen-up); :func:`estimate_affine` aligns
each with its letter's HSMM (smoothed state probabilities, under the current ``A``) and solves
the precision-weighted least squares for ``A``, with a prior toward the identity worth
:data:`PRIOR_SAMPLES` samples (one letter), twice; letters recognized with a posterior
below :data:`MIN_CONFIDENCE` at pen-up are not used. The next letter is recognized with the
adapted models; the Remote does it by mapping each sample back, ``A⁻¹ x`` (the same posterior: the
Jacobian is shared by all letters). A map whose singular values leave :data:`SCALE_BOUNDS` is
clipped (a misrecognized letter must not throw the operator off). The map is general (four
numbers): slant is in it, with size, aspect and rotation; :func:`map_components` reads it
back in the writers generator's terms, ``A = R(rotation) @ [[1, slant], [0, 1]] @ diag(sx,
sy)``.

Size within a letter: a grid of scales
--------------------------------------
The shared map comes from the letters an operator *finished*; a letter drawn bigger or smaller
than the one before is still off. :func:`scaled_params` puts every letter into the filter at
each scale of a small grid (:data:`SCALES`, log-spaced over 0.75-1.33, the placement study's
range: position, velocity and acceleration means times ``s``, covariances times ``s²``,
durations unchanged: the same time for a bigger letter), and :func:`marginal_over_scales`
sums a letter's likelihood over the grid (a uniform prior on the scale): the letter so far
decides its own size. :func:`recognize_scale_invariant` is the batch recognizer; it filters
``len(SCALES)`` times the letters of the plain filter. Online, the same numbers:
:class:`teleseg.recognition.scaled.ScaledLetterFilter` (``Remote(..., scales=SCALES)``).

MAP adaptation from recorded letters
------------------------------------
:func:`map_adapt` takes ``k`` recorded demonstrations of each letter by the operator (the
console's record mode: the letter is known) and moves the bank toward them: each
demonstration is aligned with its letter's model (smoothed state probabilities ``γ`` of
the left-to-right HMM with the bank's mean durations, as the Cloud's Baum-Welch fitted the
Gaussians; ``alignment="hsmm"`` uses the full HSMM smoother, 10-20x slower), and
every state's mean, covariance and duration is the maximum a posteriori estimate under a
conjugate prior centred on the bank's value: ``μ' = (τ μ + Σ γ x) / (τ + Σ γ)``, the covariance
likewise (:data:`MAP_TAU` samples), and the duration mean and spread from each
demonstration's expected occupancy of the state (:data:`MAP_TAU_DURATION` demonstrations).
The calibration (temperature, tails, duration sharpness) is the bank's. For 26 letters x 5
demonstrations it takes about 0.06 s of CPU (the HSMM smoother: 1.2-1.5 s; it was 13 s of
wall time at load 25-60); ``training["map_adaptation"]`` records wall and CPU seconds.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import replace

import numpy as np

from ..data.features import features as _features
from ..models import hmm as _hmm
from ..models.gaussian import log_mvn, log_student_t
from ..models.hsmm import DurationModel, HSMMParams, forward_backward

PRIOR_SAMPLES = 200.0
"""Weight of the identity in :func:`estimate_affine`, in samples of the operator's letters
(one letter's worth: a single letter's own shape must not pass for the operator's map)."""
MIN_CONFIDENCE = 0.9
"""A finished letter whose recognized letter had a posterior below this at pen-up is not
used by :class:`SpaceTracker` (a misrecognized letter would pull the map off)."""
SCALE_BOUNDS = (0.6, 1.7)
"""Singular values an estimated map may have; outside, they are clipped (0.6-1.7: what a
command's ``linear`` may carry, :data:`teleseg.protocols.messages.LINEAR_BOUNDS`)."""
SPACE_WINDOW = 10
"""Letters :class:`SpaceTracker` estimates from (the most recent)."""
SCALES = tuple(float(v) for v in np.round(np.geomspace(0.75, 1.33, 5), 4))
"""Scales of :func:`scaled_params` (log-spaced; the placement study's range, 0.75-1.33)."""
MAP_TAU = 20.0
"""Prior weight of the bank's means and covariances in :func:`map_adapt`, in samples."""
MAP_TAU_DURATION = 2.0
"""Prior weight of the bank's durations in :func:`map_adapt`, in demonstrations."""


# ----------------------------------------------------------------------------- position
def letter_starts(bank) -> np.ndarray:
    """Mean start position of every letter, shape (L, n_dims): ``bank.data["starts"]`` (the
    training demonstrations' first samples), else every letter's first state's mean."""
    starts = bank.data.get("starts")
    if starts:
        return np.array([starts[L] for L in bank.labels], dtype=float)
    i = bank.kinds.index("pos") * bank.n_dims
    return bank.hsmm.means[:, 0, i:i + bank.n_dims].copy()


def relative_bank(bank):
    """The bank with every letter's positions relative to its start (see the module
    docstring); ``data["relative"]`` is true. Velocities are unchanged."""
    if bank.data.get("relative"):
        return bank
    if "pos" not in bank.kinds:
        return replace(bank, data=dict(bank.data, relative=True))
    i = bank.kinds.index("pos") * bank.n_dims
    s = letter_starts(bank)
    shift = np.zeros(bank.hsmm.means.shape[::2])  # (L, D)
    shift[:, i:i + bank.n_dims] = s
    hs = replace(bank.hsmm, means=bank.hsmm.means - shift[:, None, :])
    gm = replace(bank.gmm, means=bank.gmm.means - shift[:, None, :])
    return replace(bank, hsmm=hs, gmm=gm, data=dict(bank.data, relative=True))


def to_relative(pos: np.ndarray) -> np.ndarray:
    """Positions (..., T, d) relative to their first sample."""
    pos = np.asarray(pos, dtype=float)
    return pos - pos[..., :1, :]


def relative_dataset(dataset):
    """Every demonstration of ``dataset`` relative to its first sample (position-invariant
    training data: a bank trained on it has tight position covariances, and its
    ``data["relative"]`` should be set, see :func:`mark_relative`)."""
    from ..data.dataset import Dataset, Demos

    return Dataset(dataset.name + "/relative",
                   {L: Demos(L, to_relative(d.pos), d.dt, d.sources, d.pen)
                    for L, d in dataset.letters.items()})


def mark_relative(bank):
    """A bank trained on :func:`relative_dataset` data, marked so (its starts are 0)."""
    return replace(bank, data=dict(bank.data, relative=True))


# ----------------------------------------------------------------------------- affine map
def _blocks(kinds, n_dims: int) -> int:
    if n_dims != 2:
        raise ValueError(f"the affine adaptation is for 2-d motions, got {n_dims} dimensions")
    return len(kinds)


def map_features(x: np.ndarray, inverse: np.ndarray) -> np.ndarray:
    """Apply a 2x2 map to every 2-d block (pos, vel, acc) of features ``x`` (..., 2 B)."""
    x = np.asarray(x, dtype=float)
    s = x.shape
    return (x.reshape(s[:-1] + (s[-1] // 2, 2)) @ np.asarray(inverse).T).reshape(s)


def map_components(A: np.ndarray) -> dict:
    """A 2x2 map as a hand: ``A = R(rotation) @ [[1, slant], [0, 1]] @ diag(sx, sy)`` (the
    order of :meth:`teleseg.data.writers.WriterStyle.linear`; ``x += slant * y`` leans the
    letters right for ``slant > 0``), from the QR decomposition of ``A`` with a positive
    diagonal. Returns ``sx``, ``sy``, ``size`` (``sqrt(sx sy)``), ``aspect`` (``sx / sy``),
    ``slant``, ``rotation`` (degrees); a reflection (``det A <= 0``) has none: ValueError."""
    A = np.asarray(A, dtype=float)
    if A.shape != (2, 2) or not np.all(np.isfinite(A)):
        raise ValueError(f"a 2x2 map of finite numbers is needed, got shape {A.shape}")
    if not np.linalg.det(A) > 0:
        raise ValueError("the map mirrors or flattens the letters (det <= 0): not a hand")
    q, u = np.linalg.qr(A)
    d = np.sign(np.diag(u))
    q, u = q * d, d[:, None] * u  # positive diagonal: q is then a rotation (det A > 0)
    sx, sy = float(u[0, 0]), float(u[1, 1])
    return {"sx": sx, "sy": sy, "size": float(np.sqrt(sx * sy)), "aspect": sx / sy,
            "slant": float(u[0, 1] / sy),
            "rotation": float(np.degrees(np.arctan2(q[1, 0], q[0, 0])))}


def clip_map(A: np.ndarray, bounds=SCALE_BOUNDS) -> np.ndarray:
    u, sv, vt = np.linalg.svd(A)
    return (u * np.clip(sv, *bounds)) @ vt


def _alignment(params: HSMMParams, x: np.ndarray, dof: float = 3.0) -> np.ndarray:
    """Smoothed state probabilities (..., T, K) of one letter's features (..., T, D) under its
    HSMM, with Student-t emissions of ``dof`` (a motion far from the model must not
    overflow the smoother); a sequence the smoother cannot align (not finite) gets the
    time-sliced alignment (state k over the k-th K-th of the samples)."""
    if np.isfinite(dof):
        ll = log_student_t(x, params.means, params.covs, dof)
    else:
        ll = log_mvn(x, params.means, params.covs)
    with np.errstate(all="ignore"):
        g = forward_backward(params, ll).smoothed_probs
    bad = ~np.all(np.isfinite(g), axis=(-1, -2))
    if np.any(bad):
        T, K = g.shape[-2:]
        sliced = np.eye(K)[np.minimum(np.arange(T) * K // T, K - 1)]
        g = np.where(bad[..., None, None], sliced, g)
    return g


def _hmm_alignment(params: HSMMParams, mean_durations: np.ndarray, x: np.ndarray,
                   dof: float = 3.0) -> np.ndarray:
    """Smoothed state probabilities (..., T, K) of features ``x`` (..., T, D) under the
    left-to-right HMM of each HSMM: state ``k`` keeps itself with ``1 - 1/d_k`` (``d_k`` its
    mean duration, ``mean_durations`` (..., K)) and leaves along the HSMM's transitions
    otherwise. This is how the Cloud fitted the Gaussians (Baum-Welch of that HMM), and it
    costs ``K^2`` per sample, not the HSMM's ``K D_max``: what keeps :func:`map_adapt` under a
    second."""
    if np.isfinite(dof):
        ll = log_student_t(x, params.means, params.covs, dof)
    else:
        ll = log_mvn(x, params.means, params.covs)
    K = params.n_states
    stay = 1.0 - 1.0 / np.maximum(np.asarray(mean_durations, float), 1.0)  # (..., K)
    A = np.asarray(params.transition_matrix, float)
    eye = np.eye(K, dtype=bool)
    stay = np.where(np.diagonal(A, 0, -2, -1) >= 1.0 - 1e-12, 1.0, stay)  # the last state
    off = np.where(eye, 0.0, A) * (1.0 - stay)[..., None]
    trans = off + eye * stay[..., None]
    with np.errstate(all="ignore"):
        g = _hmm.forward_backward(params.initial_probs, trans, ll).smoothed_probs
    bad = ~np.all(np.isfinite(g), axis=(-1, -2))
    if np.any(bad):
        T = g.shape[-2]
        sliced = np.eye(K)[np.minimum(np.arange(T) * K // T, K - 1)]
        g = np.where(bad[..., None, None], sliced, g)
    return g


def estimate_affine(params: HSMMParams, letters, kinds, n_dims: int = 2,
                    prior_samples: float = PRIOR_SAMPLES, iterations: int = 2,
                    A0: np.ndarray | None = None, dof: float = 3.0) -> np.ndarray:
    """The 2x2 map ``A`` shared by all letters (see the module docstring).

    Parameters
    ----------
    params : HSMMParams (L, K, ...) of the relative bank (the recognizer's, at its tempo)
    letters : iterable of ``(letter_index, x)`` with ``x`` (T, D) the operator's features of a
        finished letter, positions relative to its start
    kinds : the bank's feature kinds
    prior_samples : weight of the identity, in samples
    iterations : align-and-solve rounds
    A0 : start (default identity)
    dof : emission tails of the alignment (inf: Gaussian)

    Returns
    -------
    array (2, 2), singular values within :data:`SCALE_BOUNDS`
    """
    B = _blocks(kinds, n_dims)
    letters = [(int(m), np.asarray(x, dtype=float)) for m, x in letters]
    A = np.eye(2) if A0 is None else np.asarray(A0, dtype=float)
    if not letters:
        return A
    prec = np.linalg.inv(params.covs)  # (L, K, D, D)
    for _ in range(iterations):
        G = np.zeros((4, 4))
        h = np.zeros(4)
        n = 0
        inv = np.linalg.inv(A)
        for m, x in letters:
            p = params[m]
            gamma = _alignment(p, map_features(x, inv), dof)  # (T, K)
            mu = p.means.reshape(p.n_states, B, 2)  # (K, B, 2)
            # M_k (D, 4): the features of A applied to state k's means, as a map of vec(A)
            M = np.zeros((p.n_states, B, 2, 4))
            M[:, :, 0, 0:2] = mu
            M[:, :, 1, 2:4] = mu
            M = M.reshape(p.n_states, 2 * B, 4)
            MP = np.einsum("kdi,kde->kie", M, prec[m])  # M^T P: (K, 4, D)
            w = gamma.sum(0)  # (K,)
            G += np.einsum("k,kie,kej->ij", w, MP, M)
            h += np.einsum("tk,kie,te->i", gamma, MP, x)
            n += len(x)
        lam = prior_samples * np.trace(G) / (4.0 * n)
        theta = np.linalg.solve(G + lam * np.eye(4), h + lam * np.eye(2).reshape(4))
        A = clip_map(theta.reshape(2, 2))
    return A


class SpaceTracker:
    """The operator's shared 2x2 map from the letters they finished (see the module
    docstring); the spatial twin of :class:`teleseg.recognition.TempoTracker`.

    ``observe(letter, x)`` after each letter (``x``: its features, positions relative to its
    start, in the operator's frame); ``A`` and ``inverse`` are the current estimate (the
    identity before any letter); ``transform(x)`` maps features into the models' frame;
    ``reset()`` forgets the operator.
    """

    def __init__(self, bank, window: int = SPACE_WINDOW, prior_samples: float = PRIOR_SAMPLES):
        self.bank = relative_bank(bank)
        self.kinds = bank.kinds
        _blocks(self.kinds, bank.n_dims)
        if int(window) != window or window < 1:
            raise ValueError(f"window must be a whole number of letters >= 1, got {window}")
        self.window = int(window)
        self.prior_samples = float(prior_samples)
        self._letters: deque = deque(maxlen=self.window)
        self._params = {}
        self.reset()

    def reset(self) -> None:
        self._letters.clear()
        self.A = np.eye(2)
        self.inverse = np.eye(2)

    @property
    def n_letters(self) -> int:
        return len(self._letters)

    def observe(self, letter: int, x: np.ndarray, tempo: float = 1.0,
                confidence: float = 1.0) -> np.ndarray:
        """A finished letter (index ``letter`` as recognized, with posterior ``confidence`` at
        pen-up; features ``x`` (T, D), positions relative to its start) drawn at ``tempo``;
        returns the new ``A`` (unchanged below :data:`MIN_CONFIDENCE`)."""
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.bank.n_features or len(x) < 2:
            raise ValueError(f"a letter's features must have shape (T >= 2, "
                             f"{self.bank.n_features}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("a letter's features contain NaN or inf")
        if not 0 <= int(letter) < len(self.bank.labels):
            raise ValueError(f"letter must be an index below {len(self.bank.labels)}")
        if not confidence >= MIN_CONFIDENCE:
            return self.A
        self._letters.append((int(letter), x, float(tempo)))
        tempo = self._letters[-1][2]
        if tempo not in self._params:
            self._params = {tempo: self.bank.recognition_hsmm(1.0, tempo=tempo)}
        self.A = estimate_affine(self._params[tempo], [(m, v) for m, v, _ in self._letters],
                                 self.kinds, self.bank.n_dims, self.prior_samples,
                                 A0=self.A, dof=self.bank.dof)
        self.inverse = np.linalg.inv(self.A)
        return self.A

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Features (..., D) of the operator (positions relative to the letter's start) in the
        models' frame."""
        return map_features(x, self.inverse)


# ----------------------------------------------------------------------------- scale
def _check_scales(scales) -> np.ndarray:
    """A scale grid: positive numbers within :data:`~teleseg.protocols.messages.SCALE_BOUNDS`
    (0.25-4, the sizes a command to the Edge may carry)."""
    sc = np.asarray(scales, dtype=float).reshape(-1)
    if not len(sc) or not np.all(np.isfinite(sc)) or np.any(sc <= 0):
        raise ValueError(f"scales must be positive numbers, got {scales!r}")
    from ..protocols.messages import SCALE_BOUNDS as GRID_BOUNDS  # (the package imports this)

    lo, hi = GRID_BOUNDS
    if np.any(sc < lo) or np.any(sc > hi):
        raise ValueError(f"scales must lie within {lo:g}-{hi:g} (the sizes the Edge accepts), "
                         f"got {scales!r}")
    return sc


def scaled_params(params: HSMMParams, scales=SCALES) -> HSMMParams:
    """Every letter of relative-position HSMMs ``params`` (L, K, ...) at every scale: (L S, K,
    ...), letter-major (entry ``l S + j`` is letter ``l`` at ``scales[j]``). All features
    (positions relative to the start, velocities, accelerations) scale by ``s``."""
    sc = _check_scales(scales)
    S = len(sc)

    def rep(a):
        return np.repeat(np.asarray(a), S, axis=0)

    f = np.tile(sc, params.means.shape[0])  # (L S,)
    return HSMMParams(rep(params.initial_probs), rep(params.transition_matrix),
                      rep(params.means) * f[:, None, None],
                      rep(params.covs) * (f ** 2)[:, None, None, None],
                      rep(params.duration_pmf))


def marginal_over_scales(loglik: np.ndarray, n_scales: int) -> np.ndarray:
    """Letters' log-likelihoods (..., L) from those of :func:`scaled_params` (..., L S): the
    log of the mean likelihood over the scales."""
    ll = np.asarray(loglik, dtype=float)
    a = ll.reshape(ll.shape[:-1] + (ll.shape[-1] // n_scales, n_scales))
    m = a.max(-1, keepdims=True)
    m[~np.isfinite(m)] = 0.0
    with np.errstate(divide="ignore"):  # the mean as numpy's (its sum, divided)
        return np.log(np.exp(a - m).sum(-1) / n_scales) + m[..., 0]


def over_scales(loglik, state, n_scales: int, temperature: float):
    """The letters' view of a recognition of every letter at every scale (:func:`scaled_params`,
    (..., L S)): their posterior at ``temperature`` and log-likelihood marginalized over the
    scales, each letter's most likely scale (index) and its most likely state at that scale,
    shapes (..., L); and the most likely letter (...)."""
    S = int(n_scales)
    ll = marginal_over_scales(loglik, S)
    lp = ll / temperature
    best = lp.max(-1, keepdims=True)
    best[~np.isfinite(best)] = 0.0
    post = np.exp(lp - best)
    post /= post.sum(-1, keepdims=True)
    at = np.asarray(loglik).reshape(ll.shape + (S,)).argmax(-1)
    st = np.asarray(state).reshape(-1, S)[np.arange(at.size), at.ravel()].reshape(at.shape)
    return post, ll, at, st, lp.argmax(-1)


def recognize_scale_invariant(bank, x: np.ndarray, scales=SCALES, engine=None):
    """:func:`teleseg.recognition.online.recognize_batch` of features ``x`` (..., T, D)
    (positions relative to the start) with every letter at every scale, marginalized: a
    ``BatchRecognition`` over the bank's L letters (``state``: the most likely scale's)."""
    from .online import BatchRecognition, recognize_batch

    sc = _check_scales(scales)
    r = recognize_batch(scaled_params(bank.recognition_hsmm(), sc), x,
                        temperature=bank.temperature, dof=bank.dof, engine=engine)
    post, ll, _, st, _ = over_scales(r.log_likelihood, r.state, len(sc), bank.temperature)
    return BatchRecognition(post, ll, st)


# ----------------------------------------------------------------------------- MAP
def map_adapt(bank, recorded, tau: float = MAP_TAU, tau_duration: float = MAP_TAU_DURATION,
              relative: bool | None = None, alignment: str = "hmm"):
    """The bank adapted to an operator from their recorded demonstrations (see the module
    docstring).

    Parameters
    ----------
    bank : Bank (absolute, or :func:`relative_bank`)
    recorded : Dataset of the operator's demonstrations, labels among the bank's (labels
        without recordings keep the bank's models), at the bank's ``dt``
    tau, tau_duration : prior weights (samples; demonstrations)
    relative : take the recordings' positions relative to their start (default: when the
        bank is relative)
    alignment : ``"hmm"`` (default: the left-to-right HMM of the mean durations, as the
        Cloud's Baum-Welch; :func:`_hmm_alignment`) or ``"hsmm"`` (the full HSMM smoother,
        10-20x slower)

    Returns
    -------
    Bank, with ``training["map_adaptation"]`` saying from what and how long it took
    """
    t0 = time.perf_counter()
    relative = bool(bank.data.get("relative")) if relative is None else relative
    unknown = [L for L in recorded.labels if L not in bank.labels]
    if unknown:
        raise ValueError(f"recorded labels {''.join(unknown)} are not in the bank "
                         f"({''.join(bank.labels)})")
    if not tau > 0 or not tau_duration > 0:
        raise ValueError("the prior weights tau and tau_duration must be positive")
    if alignment not in ("hmm", "hsmm"):
        raise ValueError(f"alignment must be 'hmm' or 'hsmm', got {alignment!r}")
    c0 = time.process_time()
    means = bank.hsmm.means.copy()
    covs = bank.hsmm.covs.copy()
    dur = bank.durations
    mu_d = np.asarray(dur.mu, float).copy()
    sg_d = np.asarray(dur.sigma, float).copy()
    log_kind = dur.kind == "lognormal"
    counts = {}
    # letters with as many recordings are aligned in one batched smoother pass
    groups: dict[int, list[str]] = {}
    for L in recorded.labels:
        groups.setdefault(recorded[L].n_demos, []).append(L)
    for k, group in groups.items():
        idx = [bank.index(L) for L in group]
        pos = np.stack([recorded[L].pos for L in group])  # (G, k, T, d)
        if relative:
            pos = to_relative(pos)
        x = _features(pos, bank.dt, bank.kinds)  # (G, k, T, D)
        h = bank.hsmm
        p = HSMMParams(*(a[idx][:, None] for a in (h.initial_probs, h.transition_matrix,
                                                     h.means, h.covs, h.duration_pmf)))
        if alignment == "hmm":
            gamma = _hmm_alignment(p, bank.durations.untruncated_mean()[idx][:, None], x,
                                   bank.dof)  # (G, k, T, K)
        else:
            gamma = _alignment(p, x, bank.dof)
        n_k = gamma.sum((1, 2))  # (G, K)
        sx = np.einsum("gntk,gntd->gkd", gamma, x)
        mu0, cov0 = h.means[idx], h.covs[idx]
        mu1 = (tau * mu0 + sx) / (tau + n_k)[..., None]
        d = x[:, :, :, None, :] - mu1[:, None, None]  # (G, k, T, K, D)
        sxx = np.einsum("gntk,gntkd,gntke->gkde", gamma, d, d)
        dm = mu0 - mu1
        cov1 = (tau * (cov0 + dm[..., :, None] * dm[..., None, :]) + sxx) / (
            tau + n_k)[..., None, None]
        means[idx], covs[idx] = mu1, 0.5 * (cov1 + np.swapaxes(cov1, -1, -2))
        # durations: each demonstration's expected occupancy of each state
        occ = gamma.sum(2)  # (G, k, K)
        v = np.log(np.maximum(occ, 1.0)) if log_kind else occ
        new_mu = (tau_duration * mu_d[idx] + v.sum(1)) / (tau_duration + k)
        var = (tau_duration * (sg_d[idx] ** 2 + (mu_d[idx] - new_mu) ** 2)
               + ((v - new_mu[:, None]) ** 2).sum(1)) / (tau_duration + k)
        mu_d[idx], sg_d[idx] = new_mu, np.sqrt(np.maximum(var, 1e-6))
        counts.update({L: int(k) for L in group})
    durations = DurationModel(dur.kind, mu_d, np.maximum(sg_d, 1e-3), dur.max_duration)
    hs = replace(bank.hsmm, means=means, covs=covs, duration_pmf=durations.pmf())
    training = dict(bank.training, map_adaptation={
        "recorded_per_label": counts, "tau": tau, "tau_duration": tau_duration,
        "relative": relative, "alignment": alignment, "seconds": time.perf_counter() - t0,
        "cpu_seconds": time.process_time() - c0})
    return replace(bank, hsmm=hs, durations=durations, training=training)
