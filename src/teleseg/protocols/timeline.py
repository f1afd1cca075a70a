"""Where in a letter an operator or a robot is: the shared vocabulary of Remote and Edge.

A letter's *timeline* is the list of operator times at which its segments (HSMM states) began,
as the Remote's filter saw them. From a timeline and any progress time both nodes can rebuild
the HSMM forward variable at that point (a state and how long it has lasted), which is all the
synthesizer needs: so a few numbers per message replace the ``K x Dmax`` filter state.
"""

from __future__ import annotations

import numpy as np

from ..models.hsmm import HSMMParams, initial_alpha


def entries_from_states(states: np.ndarray, times: np.ndarray, n_states: int) -> np.ndarray:
    """Operator times at which each state was first reached.

    Parameters
    ----------
    states : int array (t,), the filter's most likely state of one letter after each sample
    times : array (t,), operator time of each sample (s)

    Returns
    -------
    entries : array (k + 1,) for the furthest state ``k`` reached; ``entries[j]`` is the time
        of the first sample whose state was ``>= j`` (non-decreasing by construction, so a
        filter that briefly steps back does not rewind the timeline); empty before the
        first sample.
    """
    states = np.maximum.accumulate(np.asarray(states, dtype=int))
    if not len(states):
        return np.zeros(0)  # no sample yet: no state reached
    top = min(int(states[-1]), n_states - 1)
    idx = np.searchsorted(states, np.arange(top + 1), side="left")
    return np.asarray(times, dtype=float)[idx]


def state_at(entries, t: float) -> tuple[int, float]:
    """The state the timeline is in at time ``t``, and since when."""
    entries = np.asarray(entries, dtype=float)
    k = int(np.searchsorted(entries, t, side="right") - 1)
    k = max(k, 0)
    return k, float(entries[k])


def alpha_at(params: HSMMParams, entries, t: float, dt: float) -> np.ndarray:
    """The forward variable (K, Dmax) of one letter at progress ``t``: its state from the
    timeline, and the remaining duration given how long that state has lasted,
    ``p(r | elapsed e) ∝ p(d = e + r - 1)`` (a point mass at r = 1 past ``Dmax``)."""
    K, dmax = params.duration_pmf.shape
    if entries is None or len(entries) == 0 or t < entries[0]:
        return initial_alpha(params.initial_probs, params.duration_pmf)
    k, since = state_at(entries, t)
    e = int(round((t - since) / dt)) + 1
    alpha = np.zeros((K, dmax))
    tail = params.duration_pmf[k, e - 1:] if e <= dmax else np.zeros(0)
    if tail.sum() > 0:
        alpha[k, :len(tail)] = tail / tail.sum()
    else:
        alpha[k, 0] = 1.0
    return alpha
