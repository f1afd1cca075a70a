"""The tree protocol: commit to the deepest node of the motion tree one is sure of.

The Remote recognizes at every level of the bank's motion tree (:mod:`teleseg.cloud.tree`)
at once: a super-node's posterior is the sum of its letters' calibrated posteriors (the
probability that the operator draws one of them). Each sample, the Remote looks for the
deepest super-node whose posterior has been at least ``threshold`` for ``window`` samples (the
calibrated commit rule, applied to the node); when that node is deeper than (or, after a
wrong branch, outside) the one it sent last, it sends a ``segment`` command naming the node
(``{B,P}``, its meta-segment's last state, and the timeline of the node's medoid letter). The
letter itself is the deepest node: the commit rule of Protocol II on the letters (calibrated
by default) sends it, and revisions follow as in II.

The Edge (:class:`teleseg.protocols.edge.Edge`, unchanged for this protocol but for knowing
node names) synthesizes the meta-segment from the robot's actual state and executes it
autonomously at speed-up; then, when the letter comes, it plans the letter from where the
robot is along the letter (continuing into it, or blending onto it from the robot's actual
state if the branch was wrong). A meta-segment the robot is already past is not executed.
Before any node is sure, the Edge follows the samples, as in II.
"""

from __future__ import annotations

import numpy as np

from ..recognition import CommitRule
from ..recognition.commit import calibrated_rule
from .remote import CommitRemote


class TreeRemote(CommitRemote):
    """The tree protocol's Remote (module docstring).

    Parameters
    ----------
    bank : the model bank (its ``tree``, or the tree computed from its models)
    rule : the letter commit rule (default :func:`~teleseg.recognition.commit.calibrated_rule`)
    threshold, window : a super-node is sure when its posterior is at least ``threshold`` for
        ``window`` consecutive samples (default: the calibrated rule's 0.99 and 10)
    """

    protocol = "tree"

    def __init__(self, bank, rule: CommitRule | None = None, threshold: float = 0.99,
                 window: int = 10, tree=None, **kw):
        from ..cloud.tree import tree_of

        if not 0.0 < threshold <= 1.0:
            raise ValueError(f"threshold must be in (0, 1], got {threshold}")
        if window < 1:
            raise ValueError(f"window must be >= 1 sample, got {window}")
        self.tree = tree_of(bank) if tree is None else tree
        self.nodes = self.tree.super_nodes
        self.membership = self.tree.membership(len(bank.labels))
        self.node_threshold = float(threshold)
        self.node_window = int(window)
        self._size = np.array([len(n.members) for n in self.nodes])
        super().__init__(bank, rule=rule or calibrated_rule(), **kw)

    def reset(self) -> None:
        super().reset()
        self._runs = np.zeros(len(self.nodes), dtype=int)
        self.node_sent: int | None = None  # index (into self.nodes) of the last node sent
        self.nodes_sent: list[str] = []

    def node_posteriors(self, posterior) -> np.ndarray:
        """(n_super,) posterior of every super-node: the sum of its letters'."""
        return self.membership @ np.asarray(posterior, float)

    def _sure_node(self, r) -> int | None:
        """The deepest super-node that has been sure for ``window`` samples, or None."""
        if not len(self.nodes):
            return None
        p = self.node_posteriors(r.posterior)
        sure = p >= self.node_threshold
        self._runs = np.where(sure, self._runs + 1, 0)
        ok = np.flatnonzero(self._runs >= self.node_window)
        if not ok.size:
            return None
        return int(ok[np.argmin(self._size[ok])])  # fewest members: the deepest

    def _node_command(self, t_op, i: int):
        node = self.nodes[i]
        entries = self.entries(node.medoid)[:node.last_state + 1]
        tempo = None if self.filter.tempo == 1.0 else float(self.filter.tempo)
        self.node_sent = i
        self.nodes_sent.append(node.name)
        return self._msg("segment", t_op, t_op=float(t_op), letter=node.name,
                         entries=entries, speedup=self.speedup, tempo=tempo,
                         segment=int(node.last_state), **self.placement(node.medoid))

    def _release(self, t_op, r):
        i = self._sure_node(r)
        if i is None or i == self.node_sent:
            return []
        last = self.node_sent
        if last is not None and set(self.nodes[i].members) >= set(self.nodes[last].members):
            return []  # an ancestor of the node sent: nothing new to execute
        return [self._node_command(t_op, i)]
