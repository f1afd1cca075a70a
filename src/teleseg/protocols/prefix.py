"""Which letters share a beginning (B/P/R, C/G/O, E/F, ...), from the models alone.

Both the Remote and the Edge hold the bank, so both compute the same table. A letter's nominal
path is what the synthesizer draws from the letter's start; two letters share their first
``τ`` seconds where their nominal paths stay within ``tol`` cm of each other at equal times.
"""

from __future__ import annotations

import numpy as np

from ..models.hsmm import initial_alpha
from ..synthesis.reference import synthesize


def nominal_paths(bank) -> list[np.ndarray]:
    """Per label, the synthesized path from the letter's start, shape (n_i, n_dims)."""
    out = []
    d = bank.n_dims
    for i in range(len(bank.labels)):
        p = bank.hsmm[i]
        a = initial_alpha(p.initial_probs, p.duration_pmf)
        x0 = p.means[0, :d]
        out.append(synthesize(p, a, None, x0, bank.dt, kinds=bank.kinds).positions)
    return out


def shared_prefix_table(bank, tol: float = 1.5) -> np.ndarray:
    """(L, L) seconds: ``[a, b]`` is how long letters a and b are drawn alike from the start
    (symmetric; the diagonal is the letter's nominal duration)."""
    paths = nominal_paths(bank)
    L = len(paths)
    out = np.zeros((L, L))
    for a in range(L):
        out[a, a] = (len(paths[a]) - 1) * bank.dt
        for b in range(a + 1, L):
            n = min(len(paths[a]), len(paths[b]))
            dist = np.linalg.norm(paths[a][:n] - paths[b][:n], axis=-1)
            apart = np.flatnonzero(dist > tol)
            k = int(apart[0]) if apart.size else n
            out[a, b] = out[b, a] = max(k - 1, 0) * bank.dt
    return out
