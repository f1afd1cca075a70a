"""The tree protocol's Remote (protocols/tree.py) on a hand-made tree over the test bank's
letters, {B,P,R} above {P,R}: its settings, a node's posterior, the deepest node sure for
the window, and what is sent: each node once, never an ancestor of the node sent, a node on
another branch again."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.cloud.tree import MotionTree, TreeNode, meta_segment
from teleseg.protocols import TreeRemote
from teleseg.recognition.online import RecognitionStep


def _tree(bank):
    i = {L: bank.index(L) for L in "BPR"}
    nodes = [TreeNode("{*}", tuple(range(len(bank.labels))), 0.0, -1)]
    for name, members, medoid, last in (("{B,P,R}", "BPR", "P", 1), ("{P,R}", "PR", "R", 2)):
        ms = tuple(sorted(i[L] for L in members))
        model = meta_segment(bank.letter_hsmm(medoid), last)
        nodes.append(TreeNode(name, ms, 0.5, len(nodes) - 1, i[medoid], last, model))
    nodes += [TreeNode(L, (k,), 1.0, 0) for k, L in enumerate(bank.labels)]
    return MotionTree(tuple(nodes), 1.0, 0.25)


def _step(bank, posterior):
    L = len(bank.labels)
    p = np.zeros(L)
    for label, v in posterior.items():
        p[bank.index(label)] = v
    return RecognitionStep(p, np.zeros(L), np.int64(int(np.argmax(p))), np.zeros(L, dtype=int))


def test_the_tree_remote_checks_its_threshold_and_window(small_bank):
    tree = _tree(small_bank)
    assert TreeRemote(small_bank, threshold=1.0, window=1, tree=tree).node_window == 1
    for kw, match in (({"threshold": 0.0}, "threshold"), ({"threshold": 1.01}, "threshold"),
                      ({"window": 0}, "window")):
        with pytest.raises(ValueError, match=match):
            TreeRemote(small_bank, tree=tree, **kw)
    r = TreeRemote(small_bank, tree=tree)
    assert r.node_threshold == 0.99 and r.node_window == 10  # the calibrated rule's
    p = np.zeros(len(small_bank.labels))
    p[small_bank.index("P")], p[small_bank.index("R")], p[small_bank.index("B")] = .5, .2, .1
    np.testing.assert_allclose(r.node_posteriors(p), [0.8, 0.7])


def test_the_deepest_node_sure_for_the_window_is_sent_once(small_bank):
    bank = small_bank
    remote = TreeRemote(bank, threshold=0.9, window=2, tree=_tree(bank))
    start = bank.hsmm[bank.index("R")].means[0, :2]
    for k in range(3):
        remote.observe(0.1 * k, start, (0.0, 0.0))
    both = {"P": 0.5, "R": 0.45}  # {B,P,R} and {P,R} both at 0.95
    assert remote._release(0.2, _step(bank, both)) == []  # one sure sample: not yet
    (m,) = remote._release(0.3, _step(bank, both))
    assert (m.kind, m.letter, m.segment) == ("segment", "{P,R}", 2)  # the deepest
    assert m.entries == remote.entries(bank.index("R"))[:3] and m.tempo is None
    assert remote._release(0.4, _step(bank, both)) == []  # sent already
    # only the ancestor is sure now: nothing new to execute
    up = {"B": 0.5, "P": 0.3, "R": 0.15}
    assert remote._release(0.5, _step(bank, up)) == []
    assert remote._release(0.6, _step(bank, up)) == []
    assert remote.nodes_sent == ["{P,R}"]


def test_a_node_is_sure_after_window_samples_in_a_row_at_the_threshold(small_bank):
    bank = small_bank
    remote = TreeRemote(bank, threshold=0.75, window=2, tree=_tree(bank))
    start = bank.hsmm[bank.index("B")].means[0, :2]
    remote.observe(0.0, start, (0.0, 0.0))
    at = {"B": 0.5, "P": 0.25}  # {B,P,R} exactly at the threshold, {P,R} below
    assert remote._sure_node(_step(bank, at)) is None
    assert remote._sure_node(_step(bank, {"B": 0.5, "P": 0.125})) is None  # below: reset
    assert remote._sure_node(_step(bank, at)) is None
    assert remote._sure_node(_step(bank, at)) == 0  # {B,P,R}
    (m,) = remote._release(0.1, _step(bank, at))
    assert m.letter == "{B,P,R}" and m.segment == 1
    # a deeper node later: sent too
    deep = {"P": 0.5, "R": 0.375}
    remote._release(0.2, _step(bank, deep))
    (m,) = remote._release(0.3, _step(bank, deep))
    assert m.letter == "{P,R}" and remote.nodes_sent == ["{B,P,R}", "{P,R}"]


def test_no_super_nodes_no_node_commands(small_bank):
    bank = small_bank
    nodes = (TreeNode("{*}", tuple(range(len(bank.labels))), 0.0, -1),) + tuple(
        TreeNode(L, (k,), 1.0, 0) for k, L in enumerate(bank.labels))
    remote = TreeRemote(bank, threshold=0.5, window=1, tree=MotionTree(nodes, 1.0, 0.25))
    remote.observe(0.0, bank.hsmm[0].means[0, :2], (0.0, 0.0))
    assert remote._sure_node(_step(bank, {"B": 1.0})) is None
    assert remote._release(0.0, _step(bank, {"B": 1.0})) == []


def test_the_letter_rule_is_the_calibrated_one_unless_given(small_bank):
    from teleseg.recognition import CommitRule

    tree = _tree(small_bank)
    r = TreeRemote(small_bank, tree=tree).rule_template  # default: calibrated, not the paper's
    assert (r.window, r.threshold) == (10, 0.99)
    mine = CommitRule(window=7, threshold=0.5, min_samples=3)
    r = TreeRemote(small_bank, rule=mine, tree=tree).rule_template
    assert (r.window, r.threshold, r.min_samples) == (7, 0.5, 3)


def test_a_node_command_carries_the_medoids_timeline_up_to_the_nodes_last_state(small_bank):
    # {P,R}: medoid R, last state 2. The operator draws R's nominal path, so R's timeline
    # reaches past state 2; the node command carries its entries 0..2 only (what the Edge
    # needs to place the meta-segment), not the whole timeline and not one entry less
    from teleseg.protocols.prefix import nominal_paths

    bank = small_bank
    remote = TreeRemote(bank, threshold=0.9, window=1, tree=_tree(bank))
    path = nominal_paths(bank)[bank.index("R")]
    vel = np.gradient(path, bank.dt, axis=0)
    for k in range(len(path)):
        remote.observe(k * bank.dt, path[k], vel[k])
    full = remote.entries(bank.index("R"))
    assert len(full) > 3  # the timeline goes past the node's last state
    (m,) = remote._release(len(path) * bank.dt, _step(bank, {"P": 0.5, "R": 0.45}))
    assert m.letter == "{P,R}" and m.segment == 2
    assert m.entries == full[:3]
    # then nothing is sure any more: nothing is sent (and nothing breaks)
    assert remote._release(len(path) * bank.dt, _step(bank, {"B": 0.3, "P": 0.3})) == []
    assert remote.nodes_sent == ["{P,R}"]
