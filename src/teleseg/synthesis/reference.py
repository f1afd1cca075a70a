"""Motion synthesis from a letter's HSMM (paper section 6.3, eqs. 14-16).

Pipeline, as pure functions (no I/O, no clocks):

1. **Future states** (eq. 14). From the filter state ``alpha`` at the current sample ``t``
   (:func:`teleseg.models.hsmm.online_step` / ``forward_filter``; or
   :func:`teleseg.models.hsmm.initial_alpha` to start from the beginning of the letter, the
   current sample then being the first one), the state marginals of samples ``t+1 .. t+T``
   without further observations, and their argmax per sample (:func:`predict_state_sequence`).
   The marginals equal :func:`teleseg.models.hsmm.predict_states`; for left-to-right models
   (every transition goes to a higher state index; a state either leaves or is absorbing, like
   a letter's last state) they are computed per state with one convolution each instead of one
   predict step per sample (:func:`predict_state_marginals`; compiled where numba imports,
   :func:`._fast.marginals`).
2. **Step-wise reference** (eq. 15). The means and covariances of those states, in the
   coordinates of the LQT state ``[pos, vel]`` (:func:`state_targets`): the model's feature
   vector is the concatenation of its ``kinds`` (e.g. ``("pos", "vel")`` -> ``[x, y, vx, vy]``),
   so the columns of ``pos`` and ``vel`` are picked out and everything else (``"acc"``) is
   *marginalised out* (the sub-block of a Gaussian's covariance is its marginal). A component
   of the LQT state that the model does not have (``vel`` for a ``("pos",)`` model) gets zero
   weight.
3. **Tracking** (eq. 16). ``Q_t = Sigma_hat_t^{-1}`` (of the marginal), ``R = r I``, the double
   integrator ``x = [pos, vel]``, ``u`` = acceleration, solved by :func:`.lqt.lqt_backward` and
   rolled out from the robot's actual state ``x0`` (:func:`.lqt.rollout`).

Time alignment: index 0 of the reference is the current sample (the robot is at ``x0``);
indices ``1..T`` are the predicted samples. The stage cost at index 0 does not affect the
controls. The horizon ``T`` is either given, or the expected remaining duration of the letter
(:func:`expected_remaining_steps`: the rest of the current segment plus the mean durations of
the states still to come, until the letter's absorbing last state has run its course once).

Default control weight :data:`DEFAULT_R`: with positions in cm, velocities in cm/s, ``dt =
0.01 s`` and the 2Dletters covariances, ``r = 1e-5`` (swept 1e-7..1e-3 on all 26 letters):
the synthesis from a demo's start reproduces the mean demonstration within about 0.3 cm and
each demonstration within 1.2 cm on average (its own spread); larger ``r`` cuts corners
(1e-3: 2 cm), smaller only raises the peak accelerations. See ``tests/test_synthesis.py``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from teleseg.data.features import KINDS
from teleseg.models.hsmm import HSMMParams, predict_states

from . import _fast, lqt
from .lqt import LQTError, double_integrator, lqt_backward
from .trajectory import Limits, Trajectory, limited_loop

DEFAULT_R = 1e-5
"""Default control weight ``r`` of ``R = r I`` (see the module docstring)."""

_TOL = 1e-12

CACHE_SIZE = 256
"""Models (HSMMs, and their LQT targets per kinds and speed-up) whose preparation is kept
across calls, keyed by their arrays' contents (a letter's model is the same every call)."""


def _content(a: np.ndarray) -> tuple:
    """A hashable key of an array's contents as floats: ``(shape, bytes)``."""
    a = np.ascontiguousarray(a, dtype=float)
    return a.shape, a.tobytes()


def _array(key: tuple) -> np.ndarray:
    shape, data = key
    return np.frombuffer(data, dtype=float).reshape(shape)


# --------------------------------------------------------------------------------------------
# Eq. (14): future states
# --------------------------------------------------------------------------------------------
def _check_alpha(params: HSMMParams, alpha) -> np.ndarray:
    alpha = np.asarray(alpha, dtype=float)
    shape = (params.n_states, params.max_duration)
    if params.means.ndim != 2:
        raise ValueError(f"need the parameters of one HSMM (means (K, D)), got means "
                         f"{params.means.shape}; index a bank with bank.letter_hsmm(label)")
    if alpha.shape != shape:
        raise ValueError(f"alpha must have shape (K, Dmax) = {shape}, got {alpha.shape}")
    if not np.all(np.isfinite(alpha)) or np.any(alpha < 0) or not alpha.sum() > 0:
        raise ValueError("alpha must be finite, non-negative and not all zero")
    return alpha / alpha.sum()


def _left_to_right(A: np.ndarray) -> np.ndarray | None:
    """Absorbing-state mask if ``A`` is left-to-right (no transition to a lower index; every
    diagonal entry 0, or 1 for an absorbing state), else None."""
    if np.any(np.abs(np.tril(A, -1)) > _TOL):
        return None
    d = np.diag(A)
    absorbing = np.abs(d - 1.0) <= _TOL
    if np.any((np.abs(d) > _TOL) & ~absorbing):
        return None
    return absorbing


@lru_cache(maxsize=CACHE_SIZE)
def _structure(A_key: tuple, pmf_key: tuple) -> tuple:
    """What the prediction and the horizon need of a model's transitions and durations:
    ``(absorbing mask or None, remaining lengths L or None, the duration pmfs reversed)``
    (:func:`_left_to_right`, :func:`expected_remaining_steps`, :func:`._fast.marginals`)."""
    A, pmf = _array(A_key), _array(pmf_key)
    K, D = pmf.shape
    dbar = pmf @ np.arange(1, D + 1)
    absorbing = np.abs(np.diag(A) - 1.0) <= _TOL
    Ao = np.where(absorbing[:, None], 0.0, A)
    try:
        L = np.linalg.solve(np.eye(K) - Ao, Ao @ dbar)
    except np.linalg.LinAlgError:
        L = None
    if L is not None and (not np.all(np.isfinite(L)) or np.any(L < -1e-9)):
        L = None
    lr = _left_to_right(A)
    pmf_rev = np.ascontiguousarray(pmf[:, ::-1])
    for a in (L, lr, pmf_rev):
        if a is not None:
            a.flags.writeable = False
    return lr, L, pmf_rev


def _structure_of(params: HSMMParams) -> tuple:
    """:func:`_structure` of ``params`` (its keys cost copies of A and the pmfs: a caller
    that needs it twice computes it once and passes it on)."""
    return _structure(_content(params.transition_matrix), _content(params.duration_pmf))


def predict_state_marginals(params: HSMMParams, alpha, n_steps: int) -> np.ndarray:
    """State marginals of the next ``n_steps`` samples, shape (n_steps, K).

    Equal to :func:`teleseg.models.hsmm.predict_states` (to round-off). For a left-to-right
    model the end-time distribution of each state's current or next segment is built in state
    order: ``E_j = alpha_j + (inflow_j * p_j)`` (one convolution per state, inflow from the
    lower states' ends), and the mass in state ``j`` at sample ``k`` is
    ``mass_j(now) + entered_j(<= k) - ended_j(< k)``; an absorbing state only accumulates.
    Where numba imports (:data:`.lqt.USE_KERNEL`) this runs compiled
    (:func:`._fast.marginals`, the same sums in another order). Other models fall back to
    stepping :func:`~teleseg.models.hsmm.predict_states`.
    """
    alpha = _check_alpha(params, alpha)
    n = int(n_steps)
    if n != n_steps or n < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps}")
    return _marginals(params, alpha, n)


def _marginals(params: HSMMParams, alpha: np.ndarray, n: int, st=None) -> np.ndarray:
    """:func:`predict_state_marginals` of a checked ``alpha`` and ``n`` (``st``: the model's
    :func:`_structure_of`, if known)."""
    A, pmf = params.transition_matrix, params.duration_pmf
    absorbing, _, pmf_rev = _structure_of(params) if st is None else st
    if absorbing is None:
        return predict_states(params, alpha, n)
    K, D = alpha.shape
    if lqt.USE_KERNEL:  # the same algorithm, compiled
        out = np.empty((n, K))
        _fast.marginals(np.ascontiguousarray(alpha), np.ascontiguousarray(A, dtype=float),
                        pmf_rev, absorbing, out)
        return out
    w = min(D, n)
    ended = np.zeros((K, n))  # ended[j, tau]: a segment of j ends at sample now + tau
    ended[:, :w] = alpha[:, :w]
    inflow = np.zeros((K, n + 1))  # inflow[j, k]: j is entered at sample now + k
    for j in range(K):
        if j:
            inflow[j, 1:] = A[:j, j] @ ended[:j]
        if not absorbing[j]:
            ended[j] += np.convolve(inflow[j], pmf[j])[:n]
    cum_in = np.cumsum(inflow[:, 1:], axis=1)
    cum_end = np.cumsum(ended, axis=1)
    mass = alpha.sum(-1)[:, None] + cum_in
    mass[~absorbing] -= cum_end[~absorbing]
    return np.maximum(mass, 0.0).T


def predict_state_sequence(params: HSMMParams, alpha, n_steps: int) -> np.ndarray:
    """Eq. (14): the most likely state of each of the next ``n_steps`` samples, (n_steps,)."""
    return np.argmax(predict_state_marginals(params, alpha, n_steps), axis=-1)


def _sequence(params: HSMMParams, alpha: np.ndarray, n: int, st=None) -> np.ndarray:
    """:func:`predict_state_sequence` of a checked ``alpha`` and ``n``."""
    return np.argmax(_marginals(params, alpha, n, st), axis=-1)


def current_state(alpha) -> int:
    """Most likely state at the current sample (the filter's ``h_t``, eq. 10)."""
    return int(np.argmax(np.asarray(alpha).sum(-1)))


def expected_remaining_steps(params: HSMMParams, alpha) -> float:
    """Expected number of samples after the current one until the letter is done.

    ``alpha[j, r - 1]`` is the probability that the current segment is in state ``j`` and ends
    ``r - 1`` samples from now. After it, state ``j`` contributes ``L_j``, the expected length
    of all the segments still to come, ``L_j = sum_k A_jk (dbar_k + L_k)`` with ``dbar_k`` the
    mean duration of state ``k`` and ``L = 0`` for an absorbing (final) state: the letter is
    done when its last state's segment ends.

    Raises
    ------
    ValueError
        If the model has no absorbing state reachable from everywhere (no notion of "done").
    """
    return _remaining(params, _check_alpha(params, alpha))


def _remaining(params: HSMMParams, alpha: np.ndarray, st=None) -> float:
    """:func:`expected_remaining_steps` of a checked ``alpha`` (``L`` per model, cached)."""
    L = (_structure_of(params) if st is None else st)[1]
    if L is None:
        raise ValueError("the HSMM has no final (absorbing) state reachable from every state: "
                         "give n_steps explicitly")
    rest = alpha @ np.arange(alpha.shape[1])  # (K,): expected remaining samples of the segment
    return float(rest.sum() + alpha.sum(-1) @ L)


# --------------------------------------------------------------------------------------------
# Eq. (15): step-wise reference in LQT coordinates
# --------------------------------------------------------------------------------------------
class StateTargets(NamedTuple):
    """Per HSMM state, the LQT target: ``means`` (K, n) and ``precisions`` (K, n, n)."""

    means: np.ndarray
    precisions: np.ndarray


class Reference(NamedTuple):
    """Step-wise reference of eq. (15) over a horizon of T steps."""

    states: np.ndarray
    """(T + 1,) int: index 0 the current state, then the predicted ones."""
    means: np.ndarray
    """(T + 1, n) reference states ``mu_hat_t`` in LQT coordinates ``[pos, vel]``."""
    precisions: np.ndarray
    """(T + 1, n, n) ``Q_t = Sigma_hat_t^{-1}``."""


def _check_kinds(kinds, n_features: int) -> tuple[tuple[str, ...], int]:
    kinds = tuple(kinds)
    if not kinds or any(k not in KINDS for k in kinds) or len(set(kinds)) != len(kinds):
        raise ValueError(f"kinds must be distinct entries of {KINDS}, got {kinds}")
    if n_features % len(kinds):
        raise ValueError(f"{n_features} features cannot be split into kinds {kinds}")
    return kinds, n_features // len(kinds)


def state_targets(means, covs, kinds=("pos", "vel"), order: int = 2,
                  speedup: float = 1.0) -> StateTargets:
    """HSMM state Gaussians in the coordinates of the LQT state ``[pos, vel, ...]``.

    Parameters
    ----------
    means : array, shape (K, D)
    covs : array, shape (K, D, D)
    kinds : the model's feature kinds, ``D = n_dims * len(kinds)``
    order : LQT state has the first ``order`` kinds of ``("pos", "vel", "acc")``
    speedup : float
        Time compression ``s``: the ``j``-th derivative of a motion run ``s`` times faster is
        ``s^j`` times larger, so means are scaled by ``S = diag(s^j)`` and covariances to
        ``S Sigma S`` (precisions to ``S^-1 Q S^-1``).

    Returns
    -------
    StateTargets
        Means (K, n) and precisions (K, n, n) with ``n = order * n_dims``. Kinds the LQT state
        does not have are marginalised out; LQT components the model lacks get zero weight.
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    if means.ndim != 2 or covs.shape != means.shape + means.shape[-1:]:
        raise ValueError(f"means (K, D) and covs (K, D, D) expected, got {means.shape} and "
                         f"{covs.shape}")
    kinds, d = _check_kinds(kinds, means.shape[1])
    if not (np.isfinite(speedup) and speedup > 0):
        raise ValueError(f"speedup must be a positive number, got {speedup}")
    cols, slots, scale = [], [], []
    for j, kind in enumerate(KINDS[:order]):
        if kind in kinds:
            i = kinds.index(kind)
            cols.extend(range(i * d, (i + 1) * d))
            slots.extend(range(j * d, (j + 1) * d))
            scale.extend([speedup ** j] * d)
    if not cols:
        raise ValueError(f"the model's kinds {kinds} share nothing with the LQT state "
                         f"{KINDS[:order]}")
    cols, slots, scale = np.array(cols), np.array(slots), np.array(scale)
    sub = covs[:, cols[:, None], cols[None, :]]
    try:
        np.linalg.cholesky(sub)
    except np.linalg.LinAlgError:
        raise LQTError("a state covariance (the Sigma_hat of Q = Sigma_hat^-1) is not positive "
                       "definite") from None
    prec = np.linalg.solve(sub, np.broadcast_to(np.eye(len(cols)), sub.shape))
    prec = 0.5 * (prec + np.swapaxes(prec, -1, -2)) / np.outer(scale, scale)
    K, n = means.shape[0], order * d
    mu = np.zeros((K, n))
    mu[:, slots] = means[:, cols] * scale
    Q = np.zeros((K, n, n))
    Q[:, slots[:, None], slots[None, :]] = prec
    return StateTargets(mu, Q)


def build_reference(targets: StateTargets, states) -> Reference:
    """Eq. (15) along a state sequence ``(T + 1,)``: ``mu_hat_t``, ``Q_t`` of its states."""
    states = np.asarray(states)
    return Reference(states, targets.means[states], targets.precisions[states])


def compress_states(states, speedup: float) -> np.ndarray:
    """The state sequence of the same motion ``speedup`` times faster.

    Every run (a state's stay) is shortened by ``speedup``: run boundaries ``b`` move to
    ``round(b / speedup)`` (cumulative rounding, so the total is ``round(T / speedup)`` and no
    rounding error accumulates); a run that rounds to zero samples disappears.
    """
    states = np.asarray(states)
    if states.ndim != 1 or states.size == 0:
        raise ValueError(f"states must be a non-empty 1-d sequence, got shape {states.shape}")
    if not (np.isfinite(speedup) and speedup > 0):
        raise ValueError(f"speedup must be a positive number, got {speedup}")
    if speedup == 1:
        return states.copy()
    change = np.flatnonzero(np.diff(states)) + 1
    ends = np.concatenate([change, [states.size]])
    new_ends = np.maximum(np.rint(ends / speedup).astype(int), 0)
    new_ends[-1] = max(new_ends[-1], 1)
    lengths = np.diff(np.concatenate([[0], new_ends]))
    values = states[ends - 1]
    return np.repeat(values, np.maximum(lengths, 0))


# --------------------------------------------------------------------------------------------
# Eq. (16): synthesis
# --------------------------------------------------------------------------------------------
def _initial_state(x0, d: int) -> np.ndarray:
    x0 = np.asarray(x0, dtype=float)
    if x0.shape == (d,):
        x0 = np.concatenate([x0, np.zeros(d)])  # a robot given by its position is at rest
    if x0.shape != (2 * d,):
        raise ValueError(f"x0 must be a position ({d},) or a state [pos, vel] ({2 * d},), "
                         f"got shape {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0 contains NaN or inf")
    return x0


def _check_positive(name: str, v) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {v!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive number, got {v}")
    return v


def horizon(params: HSMMParams, alpha, n_steps: int | None = None) -> int:
    """``n_steps`` if given, else the rounded expected remaining duration (at least 1)."""
    if n_steps is None:
        alpha = _check_alpha(params, alpha)
    return _horizon(params, alpha, n_steps)


def _horizon(params: HSMMParams, alpha: np.ndarray, n_steps: int | None, st=None) -> int:
    """:func:`horizon` of a checked ``alpha``."""
    if n_steps is None:
        return max(1, int(round(_remaining(params, alpha, st))))
    n = int(n_steps)
    if n != n_steps or n < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps}")
    return n


def track(reference: Reference, x0, dt: float, r: float = DEFAULT_R, t0: float = 0.0,
          speedup: float = 1.0, limits: Limits | None = None) -> Trajectory:
    """LQT (eq. 16) of a step-wise reference on the double integrator, from state ``x0``.

    ``R = r I``; with ``limits`` the rollout keeps ``||u|| <= a_max`` and ``||v|| <= v_max``
    (:func:`.trajectory.rollout_limited`), otherwise it is the exact unconstrained optimum.
    """
    dt, r, d, x0, A, B = _tracking_system(reference.means.shape[1], x0, dt, r)
    sol = lqt_backward(A, B, reference.precisions, r * np.eye(d), reference.means)
    return _run_law(sol.K, sol.k, A, B, x0, d, dt, t0, np.asarray(reference.states), speedup,
                    limits)


def _tracking_system(n: int, x0, dt: float, r: float) -> tuple:
    """:func:`track`'s checked ``dt``, ``r`` and ``x0``, the position dimensions ``d`` of its
    [pos, vel] LQT state of ``n`` components, and the double integrator ``A, B``."""
    dt = _check_positive("dt", dt)
    r = _check_positive("r", r)
    d = n // 2
    if n != 2 * d:
        raise ValueError(f"track needs the [pos, vel] LQT state, got {n} components")
    x0 = _initial_state(x0, d)
    A, B = double_integrator(dt, d, order=2)
    return dt, r, d, x0, A, B


def _run_law(K, k, A, B, x0, d: int, dt: float, t0: float, states, speedup: float,
             limits: Limits | None) -> Trajectory:
    """The rollout of the law ``u_t = k_t - K_t x_t`` from ``x0`` (within ``limits``, if
    any: :func:`.trajectory.rollout_limited`'s), as the Trajectory of :func:`track`."""
    clipped = 0
    if limits is None:
        x, u = lqt.closed_loop(K, k, A, B, x0)
    else:
        x, u, clipped = limited_loop(K, k, A, B, x0, d, dt, limits)
    T = u.shape[0]
    return Trajectory(t0 + dt * np.arange(T + 1), x[:, :d], x[:, d:], u, states, dt,
                      float(speedup), int(clipped))


def synthesize(params: HSMMParams, alpha, n_steps: int | None, x0, dt: float,
               r: float = DEFAULT_R, kinds=("pos", "vel"), t0: float = 0.0,
               speedup: float = 1.0, limits: Limits | None = None) -> Trajectory:
    """Synthesize the rest of a letter from the HSMM, starting at the robot's state.

    Parameters
    ----------
    params : HSMMParams of one letter (``bank.letter_hsmm(label)``)
    alpha : array, shape (K, Dmax)
        Filter state at the current sample (``initial_alpha(...)`` for the letter's start).
    n_steps : int or None
        Horizon in nominal (1x) samples; None: :func:`expected_remaining_steps`.
    x0 : array, shape (n_dims,) or (2 n_dims,)
        Robot position (then at rest) or ``[pos, vel]`` at the current sample.
    dt : float
        Seconds per sample of the model (``bank.dt``).
    r : float
        Control weight, ``R = r I``.
    kinds : the model's feature kinds (``bank.kinds``)
    t0 : time stamp of the current sample
    speedup : float
        Execute ``s`` times faster: the predicted state runs are shortened by ``s``
        (:func:`compress_states`), reference velocities scaled by ``s`` (and the covariances
        accordingly, :func:`state_targets`), and ``r`` divided by ``s^4`` so that accelerations
        ``s^2`` times larger cost what the nominal ones did. Checking limits and choosing a
        feasible ``s`` is :func:`teleseg.synthesis.retime.synthesize_fast`'s job.
    limits : Limits, optional
        Enforce them in the rollout (clipping), see :func:`track`.

    Returns
    -------
    Trajectory
        ``T + 1`` samples (``T = round(n_steps / s)``), ``states`` the reference's states.
    """
    alpha = _check_alpha(params, alpha)
    speedup = _check_positive("speedup", speedup)
    st = _structure_of(params)  # once, for the horizon and the prediction
    future = _sequence(params, alpha, _horizon(params, alpha, n_steps, st), st)
    return synthesize_predicted(params, alpha, future, x0, dt, r, kinds, t0, speedup, limits)


def synthesize_predicted(params: HSMMParams, alpha: np.ndarray, future: np.ndarray, x0,
                         dt: float, r: float = DEFAULT_R, kinds=("pos", "vel"),
                         t0: float = 0.0, speedup: float = 1.0,
                         limits: Limits | None = None) -> Trajectory:
    """:func:`synthesize` from an already predicted state sequence ``future``
    (:func:`predict_state_sequence` of the checked ``alpha``), so that several speed-ups of
    one prediction cost one prediction.

    The same numbers as ``track(build_reference(state_targets(...), states), ...)`` of the
    current state and ``future`` compressed by ``speedup``; what depends only on the model
    (the targets, their LQT weights and their checks) is prepared once per model, kinds and
    speed-up and kept (:data:`CACHE_SIZE`), and the recursion weights each step by its state's
    weights instead of stacking a copy per step."""
    if speedup != 1:
        future = compress_states(future, speedup)
    states = np.concatenate([[current_state(alpha)], future])
    prep = _prepared(_content(params.means), _content(params.covs), tuple(kinds),
                     float(speedup))
    return _track_states(prep, states, x0, dt, r / speedup ** 4, t0, speedup, limits)


class _Prepared(NamedTuple):
    """A model's LQT targets (:func:`state_targets`), checked as :func:`.lqt.lqt_backward`
    checks its weights, and their augmented stage weights (:func:`.lqt.augmented_weights`)."""

    targets: StateTargets
    weights: np.ndarray  # (K, n + 1, n + 1)


@lru_cache(maxsize=CACHE_SIZE)
def _prepared(means_key: tuple, covs_key: tuple, kinds: tuple, speedup: float) -> _Prepared:
    t = state_targets(_array(means_key), _array(covs_key), kinds, 2, speedup)
    Q, mu = lqt._as_float("Q", t.precisions), lqt._as_float("r", t.means)
    lqt._check_symmetric("Q", Q, True)
    lqt._check_psd_q(Q)
    Qa = lqt.augmented_weights(Q, mu)
    for a in (Q, mu, Qa):
        a.flags.writeable = False
    return _Prepared(StateTargets(mu, Q), Qa)


def _track_states(prep: _Prepared, states: np.ndarray, x0, dt: float, r: float, t0: float,
                  speedup: float, limits: Limits | None) -> Trajectory:
    """:func:`track` of the reference ``build_reference(prep.targets, states)``."""
    dt, r, d, x0, A, B = _tracking_system(prep.targets.means.shape[1], x0, dt, r)
    R = np.broadcast_to(r * np.eye(d), (len(states) - 1, d, d))
    _, X = lqt.solve_augmented(A, B, prep.weights, states, R)
    n = 2 * d
    return _run_law(X[:, :, :n], -X[:, :, n], A, B, x0, d, dt, t0, states, speedup, limits)


def synthesize_letter(bank, label: str, x0, alpha=None, n_steps: int | None = None,
                      **kwargs) -> Trajectory:
    """:func:`synthesize` with the model, ``dt`` and kinds of a :class:`~teleseg.cloud.Bank`;
    ``alpha`` None starts from the beginning of the letter."""
    from teleseg.models.hsmm import initial_alpha

    params = bank.letter_hsmm(label)
    if alpha is None:
        alpha = initial_alpha(params.initial_probs, params.duration_pmf)
    return synthesize(params, alpha, n_steps, x0, bank.dt, kinds=bank.kinds, **kwargs)
