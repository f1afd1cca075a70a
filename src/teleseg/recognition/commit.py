"""When the Remote commits to a letter: the rule the protocols live on."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class CommitRule:
    """Commit when the same letter has been on top for ``window`` consecutive samples.

    The paper's rule is ``window=40`` (0.6 s at 60 Hz) with no threshold. ``threshold``, if
    given, also requires the top letter's posterior to be at least that at the commit sample;
    ``min_samples`` delays any commit until that many samples were seen.

    ``update(top, posterior_of_top)`` returns the committed letter index once, at the sample
    the rule fires, and ``None`` otherwise; ``committed`` keeps it until ``reset()``.
    """

    window: int = 40
    threshold: float | None = None
    min_samples: int = 0
    committed: int | None = field(default=None, init=False)
    commit_t: int | None = field(default=None, init=False)
    _run_letter: int | None = field(default=None, init=False)
    _run: int = field(default=0, init=False)
    _t: int = field(default=0, init=False)

    def __post_init__(self):
        if self.window < 1:
            raise ValueError(f"window must be >= 1 sample, got {self.window}")
        if self.threshold is not None and not 0.0 <= self.threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {self.threshold}")

    def reset(self) -> None:
        self.committed = None
        self.commit_t = None
        self._run_letter = None
        self._run = 0
        self._t = 0

    def update(self, top: int, posterior: float = 1.0) -> int | None:
        if not np.isfinite(posterior):
            raise ValueError(f"posterior must be finite, got {posterior}")
        self._t += 1
        top = int(top)
        if top == self._run_letter:
            self._run += 1
        else:
            self._run_letter, self._run = top, 1
        if self.committed is not None:
            return None
        if (self._run >= self.window and self._t >= self.min_samples
                and (self.threshold is None or posterior >= self.threshold)):
            self.committed, self.commit_t = top, self._t
            return top
        return None


def calibrated_rule() -> CommitRule:
    """The commit rule calibrated in ``teleseg bench recognition``: the tempered posterior of
    the top letter at least 0.99 for 10 consecutive samples."""
    return CommitRule(window=10, threshold=0.99)
