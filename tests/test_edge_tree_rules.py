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


def test_a_meta_segment_within_one_sample_of_its_end_is_not_executed(shared_bank):  # noqa: F811
    """``progress >= node end - dt``: a robot that has followed the operator to one sample
    before the meta-segment's expected end has nothing of it left to execute; a hair before
    that, it plans it."""
    from teleseg.protocols import Edge, Message

    node = shared_bank.tree.super_nodes[0]
    dt = shared_bank.dt
    planned = []
    for before in (0.0, 1e-6):
        edge = Edge(shared_bank)
        edge.reset(np.zeros(2))
        cmd = _cmd("segment", 2, node.name, node.last_state)
        at = edge._node_end(cmd) - dt - before
        edge.on_message(at, Message("sample", 1, at, 2.5, t_op=at, position=(0.0, 0.0),
                                    velocity=(0.0, 0.0)))
        edge.update(at)
        assert edge.progress == at
        edge.on_message(at, cmd)
        planned.append(edge.plan is not None)
    assert planned == [False, True]
