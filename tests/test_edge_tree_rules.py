"""An Edge rule for the motion tree's super-nodes that mutation testing found unguarded,
on test_tree's hand-made alphabet ("a" and "b" share their first leg)."""

from __future__ import annotations

import numpy as np

from tests.test_tree import _cmd, shared_bank, shared_data  # noqa: F401 (fixtures)


def test_a_super_nodes_segments_are_checked_from_zero(shared_bank):  # noqa: F811
    """``0 <= segment < model.n_states`` for a super-node: its first state is a segment the
    Edge executes, a negative one it refuses."""
    from teleseg.protocols import Edge

    node = shared_bank.tree.super_nodes[0]
    for seq, seg, ok in ((1, 0, True), (2, -1, False)):
        edge = Edge(shared_bank)
        edge.reset(np.zeros(2))
        edge.on_message(0.1, _cmd("segment", seq, node.name, seg))
        assert (edge.stats.rejected == 0) == ok, seg
        assert (edge.plan is not None) == ok, seg
