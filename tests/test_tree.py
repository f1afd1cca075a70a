"""The motion tree (teleseg.cloud.tree), the tree protocol and the speed-up on demand, on a
hand-made alphabet whose letters "a" and "b" share their first half exactly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from teleseg.cloud.bank import Bank, BankError
from teleseg.cloud.tree import build_tree, covers, node_members, tree_of

DT = 1.0 / 60.0
N = 90  # samples per demonstration: 1.5 s


def _stroke(corners, rng, n=N):
    """A polyline through ``corners`` at minimum-jerk timing per leg, slightly perturbed."""
    corners = np.asarray(corners, float)
    legs = len(corners) - 1
    per = np.full(legs, n // legs)
    per[: n - per.sum()] += 1
    out = []
    for i in range(legs):
        s = np.linspace(0, 1, per[i], endpoint=i == legs - 1)
        s = 10 * s**3 - 15 * s**4 + 6 * s**5
        out.append(corners[i] + s[:, None] * (corners[i + 1] - corners[i]))
    p = np.concatenate(out)
    return p + rng.normal(0, 0.05, size=2) + rng.normal(0, 0.02, size=p.shape)


@pytest.fixture(scope="module")
def shared_data():
    from teleseg.data.dataset import Dataset, Demos

    rng = np.random.default_rng(0)
    shapes = {"a": [(-6, 0), (0, 0), (0, 6)],  # the same first leg...
              "b": [(-6, 0), (0, 0), (0, -6)],  # ...then up or down
              "c": [(4, 6), (4, -6), (-4, -6)]}
    return Dataset("shared", {
        L: Demos(L, np.stack([_stroke(c, rng) for _ in range(6)]), DT,
                 tuple(f"{L}{i}" for i in range(6)))
        for L, c in shapes.items()})


@pytest.fixture(scope="module")
def shared_bank(shared_data):
    from teleseg.cloud.train import TrainConfig, train_bank

    train, _ = shared_data.split(5)
    return train_bank(train, TrainConfig(n_states=6, max_iter=15)).with_tree()


def test_tree_finds_the_shared_beginning(shared_bank):
    tree = shared_bank.tree
    (node,) = tree.super_nodes
    assert node.name == "{a,b}"
    assert node_members(node.name) == ("a", "b") and node_members("a") is None
    # the first leg is half of the letter, 0.75 s; drawn alike for most of it
    assert 0.4 < node.shared_s < 0.9
    # the meta-segment: the medoid's first states, none of which ends after the shared time
    ends = np.cumsum(shared_bank.durations.mean()[node.medoid]) * DT
    assert ends[node.last_state] <= node.shared_s + 1e-9
    assert node.model.n_states == node.last_state + 1
    A = node.model.transition_matrix
    assert A[-1, -1] == 1.0 and np.allclose(A.sum(-1), 1.0)
    assert [n.name for n in tree.chain(shared_bank.index("a"))] == ["{a,b}"]
    assert tree.chain(shared_bank.index("c")) == []
    leaves = [n for n in tree.nodes if n.is_leaf]
    assert [n.name for n in leaves] == ["a", "b", "c"]
    assert covers("{a,b}", "a") and not covers("{a,b}", "c") and covers("c", "c")


def test_tree_round_trips_through_the_bank_file(shared_bank):
    again = Bank.from_bytes(shared_bank.to_bytes())
    for x, y in zip(shared_bank.tree.nodes, again.tree.nodes, strict=True):
        assert (x.name, x.members, x.shared_s, x.parent, x.medoid, x.last_state) == \
            (y.name, y.members, y.shared_s, y.parent, y.medoid, y.last_state)
        if x.model is not None:
            for f in dataclasses.fields(x.model):
                np.testing.assert_array_equal(getattr(x.model, f.name), getattr(y.model, f.name))
    assert again.content_hash == shared_bank.content_hash
    # a bank without a tree: the protocols compute the same one from its models
    bare = dataclasses.replace(shared_bank, tree=None)
    assert [n.name for n in tree_of(bare).nodes] == [n.name for n in shared_bank.tree.nodes]
    assert Bank.from_bytes(bare.to_bytes()).tree is None


def test_plot_draws_the_tree(shared_bank, tmp_path):
    from teleseg.viz.tree import plot_motion_tree

    p = plot_motion_tree(shared_bank, tmp_path / "tree.png")
    assert p.stat().st_size > 10_000


def test_a_tree_with_members_outside_the_bank_is_refused(shared_bank):
    from teleseg.cloud.bank import pack, unpack

    meta, arrays = unpack(shared_bank.to_bytes())
    meta["tree"]["nodes"][1]["members"] = [0, 7]
    with pytest.raises(BankError, match="tree node 1 has members"):
        Bank.from_bytes(pack(meta, arrays))


def test_no_super_node_where_no_letters_share_a_beginning(shared_bank):
    tree = build_tree(shared_bank, min_shared_s=2.0)
    assert tree.super_nodes == [] and len(tree.nodes) == 4
    with pytest.raises(ValueError, match="tolerance"):
        build_tree(shared_bank, tol_cm=0.0)
